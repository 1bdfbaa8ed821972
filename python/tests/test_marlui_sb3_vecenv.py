"""marlui.sb3_vecenv.BatchedVecEnv: SB3's VecEnv contract (shapes, dtypes, auto-reset,
terminal_observation, episode infos), agreement with the single-agent views' rewards and
episode lengths, and a short PPO run. Needs stable-baselines3 (skips without it, except under
CI=true)."""

from __future__ import annotations

import os

import marlui
import numpy as np
import pytest

if os.environ.get("CI") == "true":
    import stable_baselines3  # noqa: F401
else:
    pytest.importorskip("stable_baselines3")

from marlui.sb3_vecenv import BatchedVecEnv, batched_env


def _contract(env: BatchedVecEnv, steps: int) -> int:
    n = env.num_envs
    env.seed(4)
    obs = env.reset()
    assert obs.shape == (n, *env.observation_space.shape)
    assert obs.dtype == np.float32
    assert len(env.reset_infos) == n
    finished = 0
    lengths = np.zeros(n, dtype=np.int64)
    for _ in range(steps):
        actions = np.stack([env.action_space.sample() for _ in range(n)])
        env.step_async(actions)
        new_obs, rews, dones, infos = env.step_wait()
        assert new_obs.shape == obs.shape and new_obs.dtype == np.float32
        assert rews.shape == (n,) and rews.dtype == np.float32
        assert dones.shape == (n,) and dones.dtype == np.bool_
        assert len(infos) == n
        assert not np.shares_memory(new_obs, obs)
        assert all(env.observation_space.contains(o) for o in new_obs)
        lengths += 1
        for i in range(n):
            if dones[i]:
                finished += 1
                info = infos[i]
                term_obs = info["terminal_observation"]
                assert term_obs.shape == env.observation_space.shape
                assert env.observation_space.contains(term_obs)
                assert info["episode"]["l"] == lengths[i]
                assert info["n_actions"] == lengths[i]
                assert isinstance(info["TimeLimit.truncated"], bool)
                assert info["TimeLimit.truncated"] == (not info["success"])
                lengths[i] = 0
            else:
                assert infos[i] == {}
        obs = new_obs
    return finished


@pytest.mark.parametrize(
    ("agent", "config"),
    [
        ("interface", {}),
        ("user", {"interface_policy": "static"}),
        ("user", {"interface_policy": "random"}),
        ("interface", {"learned_motor": True}),
        ("user", {"interface_policy": "oracle", "learned_motor": True}),
    ],
)
def test_vecenv_contract_and_autoreset(agent: str, config: dict) -> None:
    cfg = dict(config)
    policy = cfg.pop("interface_policy", "static")
    env = BatchedVecEnv(agent, num_envs=12, interface_policy=policy, **cfg)
    assert _contract(env, 80) > 5
    assert env.get_attr("render_mode") == [None] * 12
    assert env.get_attr("action_space", [0, 1]) == [env.action_space] * 2
    assert env.env_is_wrapped(object, 3) == [False]  # type: ignore[arg-type]
    env.env_method("set_curriculum_mean", None)
    with pytest.raises(NotImplementedError):
        env.env_method("set_curriculum_mean", None, indices=[0])
    with pytest.raises(NotImplementedError):
        env.set_attr("x", 1)
    env.close()


MASK = (1 << 64) - 1


def _seeds(seed: int, n: int) -> list[int]:
    """The vector env's documented per-environment seeds (SplitMix64 of ``seed``; the first
    draw seeds its action sampler)."""

    def sm(state: int) -> tuple[int, int]:
        state = (state + 0x9E3779B97F4A7C15) & MASK
        z = ((state ^ (state >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return state, z ^ (z >> 31)

    state, _ = sm(seed)
    out = []
    for _ in range(n):
        state, s = sm(state)
        out.append(s)
    return out


@pytest.mark.parametrize(
    ("agent", "policy", "config"),
    [
        ("interface", "static", {}),
        ("user", "static", {}),
        ("user", "oracle", {}),
        ("interface", "static", {"learned_motor": True}),
    ],
)
def test_batched_view_equals_the_single_agent_views(
    agent: str, policy: str, config: dict
) -> None:
    """Same seeds, same actions: the batched view steps exactly as ``n`` copies of
    ``interface_env`` / ``user_env`` under SB3's auto-reset (observations, rewards, dones,
    terminal observations, episode metrics)."""
    n, seed = 6, 77
    env = batched_env(agent, "character_creation", n, policy, seed=seed, config=config)
    obs = env.reset()
    singles = [
        marlui.interface_env(**config)
        if agent == "interface"
        else marlui.user_env(interface_policy=policy, **config)
        for _ in range(n)
    ]
    for i, (s, sd) in enumerate(zip(singles, _seeds(seed, n), strict=True)):
        o, _ = s.reset(seed=sd)
        np.testing.assert_array_equal(o, obs[i])
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(150):
        actions = np.stack([s.action_space.sample() for s in singles])
        if agent == "user":  # mostly sensible picks, so that episodes also succeed
            scripted = [s._native.scripted_user() for s in singles]
            actions = np.where(rng.random(n) < 0.7, scripted, actions)
        env.step_async(actions)
        obs, rews, dones, infos = env.step_wait()
        for i, s in enumerate(singles):
            o, r, te, tr, info = s.step(actions[i])
            assert rews[i] == pytest.approx(r, abs=1e-6)
            assert dones[i] == (te or tr)
            if te or tr:
                ended += 1
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == (tr and not te)
                assert infos[i]["n_actions"] == info["n_actions"]
                assert infos[i]["success"] == info["success"]
                o, _ = s.reset()
            np.testing.assert_array_equal(obs[i], o)
    assert ended > 10


def test_ppo_learns_on_the_batched_env_without_crashing() -> None:
    from stable_baselines3 import PPO

    env = batched_env("interface", "character_creation", 8, seed=0)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=32,
        batch_size=64,
        n_epochs=1,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    assert len(model.ep_info_buffer) > 0
    env.close()
