"""The four application tasks through the Python API: reference policies need the action
counts their UIs imply, and the learned motor level takes its own turn."""

from __future__ import annotations

import marlui
import numpy as np
import pytest


def run(env: marlui.MarluiParallelEnv, policy: str) -> dict:
    """Scripted user (and scripted motor level) against a reference interface, one turn per
    parallel step; returns the final step infos."""
    while True:
        turn = env.turn
        iface = env.static_interface() if policy == "static" else env.oracle_interface()
        actions: dict[str, object] = {"interface": iface, "user": env.scripted_user()}
        if "user_motor" in env.possible_agents:
            actions["user_motor"] = env.scripted_motor()
        _, rewards, term, trunc, infos = env.step(actions)
        if turn != "interface":
            assert rewards["user"] == rewards["interface"]
        if term["user"] or trunc["user"]:
            return infos["user"]


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_photo_menu_static_two_clicks_oracle_one(k: int) -> None:
    env = marlui.parallel_env("photo_menu", endpoint_noise=False)
    for seed in range(10):
        env.reset(seed=seed, options={"iad": k})
        assert run(env, "static")["n_actions"] == 2 * k
        env.reset(seed=seed, options={"iad": k})
        assert run(env, "oracle")["n_actions"] == k


def test_number_entry_six_presses_either_way() -> None:
    env = marlui.parallel_env("number_entry", endpoint_noise=False)
    times = {"static": 0.0, "oracle": 0.0}
    for seed in range(50):
        for policy in times:
            env.reset(seed=seed)
            info = run(env, policy)
            assert info["success"] and info["n_actions"] == 6
            times[policy] += info["task_time"]
    assert times["oracle"] < times["static"]


def test_block_building_static_two_actions_per_block_oracle_one() -> None:
    env = marlui.parallel_env("block_building", endpoint_noise=False)
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        # Blocks to place, counted from the goal encoding g at the end of the user obs.
        total = int(obs["user"][-3 * 3 * 4 :].sum())
        assert run(env, "static")["n_actions"] == 2 * total
        env.reset(seed=seed)
        assert run(env, "oracle")["n_actions"] == total


def test_out_of_reach_cannot_be_solved_alone() -> None:
    env = marlui.parallel_env("out_of_reach", endpoint_noise=False)
    assert env.possible_agents == ["interface", "user", "user_motor"]
    for seed in range(10):
        env.reset(seed=seed)
        info = run(env, "static")
        assert not info["success"] and info["n_actions"] == env._native.max_steps
        env.reset(seed=seed)
        info = run(env, "oracle")
        assert info["success"] and info["n_actions"] == 1


def test_learned_motor_turns_in_the_vector_env() -> None:
    n = 64
    v = marlui.vector_env("out_of_reach", num_envs=n)
    obs, _ = v.reset(seed=0)
    assert list(obs) == ["interface"]
    seen = []
    for _ in range(9):
        seen.append(v.turn)
        obs, rew, *_ = v.step(v.sample_actions())
        if seen[-1] != "user_motor":
            for agent in v.agents:
                assert not rew[agent].any(), "rewards arrive on the motor turn only"
    assert seen == ["interface", "user", "user_motor"] * 3
    # The motor observation carries the user's target, one-hot.
    v.step(v.sample_actions())
    user = v.sample_actions()["user"]
    obs, *_ = v.step({"user": user})
    motor = obs["user_motor"]
    np.testing.assert_array_equal(motor[:, 2:].argmax(axis=1), user)
    assert (motor[:, 2:].sum(axis=1) == 1).all()
    bad = {"user_motor": np.full((n, 3), 1.5, dtype=np.float32)}
    with pytest.raises(ValueError, match="'user_motor'.*Box"):
        v.step(bad)


def test_goal_holdout_resets_steps_and_rejects_bad_values() -> None:
    v = marlui.vector_env(
        "character_creation", 8, goal_fraction=0.5, goal_holdout=True, goal_split_seed=1
    )
    v.reset(seed=0)
    for _ in range(40):
        v.step(v.sample_actions())
    # Every drawn goal is a held-out one, and the training run's goals are the others.
    for holdout in (False, True):
        env = marlui.parallel_env(
            "photo_menu", goal_fraction=0.5, goal_split_seed=1, goal_holdout=holdout
        )
        for seed in range(20):
            env.reset(seed=seed)
            assert env._native.goal_in_training_set() is (not holdout)
    for bad in ({"goal_fraction": 0.0}, {"goal_fraction": 1.5}, {"goal_holdout": True}):
        with pytest.raises(ValueError, match="goal_fraction|empty"):
            marlui.vector_env("character_creation", 8, **bad)
    with pytest.raises(ValueError, match="goal_split_seed"):
        marlui.vector_env("photo_menu", 2, goal_fraction=0.5, goal_split_seed=-1)
