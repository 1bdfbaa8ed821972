"""vector_env: shapes, determinism, auto-reset, agreement with parallel_env, GIL release."""

from __future__ import annotations

import threading
import time

import marlui
import numpy as np
import pytest


def test_shapes_dtypes_and_sampled_actions_are_valid() -> None:
    n = 16
    v = marlui.vector_env(num_envs=n)
    obs, infos = v.reset(seed=1)
    assert list(obs) == ["interface"]
    assert obs["interface"].shape == (n, 142) and obs["interface"].dtype == np.float32
    assert v.observe("user").shape == (n, 77)
    for step in range(20):
        a = v.sample_actions()
        assert a["interface"].shape == (n, 3) and a["user"].shape == (n,)
        for i in range(n):
            assert v.single_action_space("interface").contains(a["interface"][i])
            assert v.single_action_space("user").contains(a["user"][i])
        obs, rew, term, _trunc, infos = v.step(a)
        nxt = "user" if step % 2 == 0 else "interface"
        assert list(obs) == [nxt] and v.turn == nxt
        np.testing.assert_array_equal(obs[nxt], v.observe(nxt))
        assert obs[nxt].min() >= 0.0 and obs[nxt].max() <= 1.0
        for agent in v.agents:
            assert rew[agent].shape == (n,) and term[agent].dtype == np.bool_
        assert set(infos) == {"n_actions", "task_time", "success"}


def test_same_seed_same_trajectory() -> None:
    def run(seed: int) -> list[np.ndarray]:
        v = marlui.vector_env(num_envs=8)
        v.reset(seed=seed)
        out = []
        for _ in range(80):
            o, r, *_ = v.step(v.sample_actions())
            out += [*o.values(), r["user"]]
        return out

    a, b, c = run(4), run(4), run(5)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_autoreset_reports_the_finished_episode_and_starts_a_new_one() -> None:
    n = 32
    v = marlui.vector_env(num_envs=n, endpoint_noise=False)
    v.reset(seed=2)
    steps = np.zeros(n, dtype=np.int64)
    finished = 0
    for _ in range(60):
        a = v.sample_actions()
        v.step(a)  # the interface's turn: no episode can end here
        assert v.turn == "user"
        _obs, _, term, trunc, infos = v.step(a)
        steps += 1
        done = term["user"] | trunc["user"]
        # The metrics of a finished env describe the finished episode.
        np.testing.assert_array_equal(infos["n_actions"][done], steps[done])
        np.testing.assert_array_equal(infos["success"][done], term["user"][done])
        np.testing.assert_array_equal(infos["n_actions"][~done], steps[~done])
        finished += int(done.sum())
        steps[done] = 0
    assert finished > 20


MASK = (1 << 64) - 1


def splitmix64(state: int) -> tuple[int, int]:
    """SplitMix64 (Steele et al. 2014), written here from its definition."""
    state = (state + 0x9E3779B97F4A7C15) & MASK
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return state, z ^ (z >> 31)


def test_vector_env_equals_parallel_envs_with_the_documented_seeds() -> None:
    n, seed = 5, 1234
    v = marlui.vector_env(num_envs=n)
    obs_v, _ = v.reset(seed=seed)
    state, _ = splitmix64(seed)  # the first draw seeds the action sampler
    singles = []
    for _ in range(n):
        state, s = splitmix64(state)
        p = marlui.parallel_env()
        p.reset(seed=s)
        singles.append(p)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(300):
        a = {"interface": rng.integers(0, 16, (n, 3)), "user": rng.integers(0, 4, n)}
        obs_v, rew_v, term_v, trunc_v, info_v = v.step(a)
        for i, p in enumerate(singles):
            o, r, te, tr, info = p.step(
                {"interface": a["interface"][i], "user": a["user"][i]}
            )
            assert r["user"] == pytest.approx(float(rew_v["user"][i]), abs=1e-6)
            assert te["user"] == term_v["user"][i] and tr["user"] == trunc_v["user"][i]
            assert info["user"]["n_actions"] == info_v["n_actions"][i]
            if te["user"] or tr["user"]:
                ended += 1
                o, _ = p.reset()
            nxt = v.turn
            np.testing.assert_array_equal(o[nxt], obs_v[nxt][i])
            other = "user" if nxt == "interface" else "interface"
            np.testing.assert_array_equal(o[other], v.observe(other)[i])
    assert ended > 10


def test_step_releases_the_gil() -> None:
    v = marlui.vector_env(num_envs=100_000)
    v.reset(seed=0)
    a = v.sample_actions()
    t0 = time.perf_counter()
    v.step(a)
    single = time.perf_counter() - t0
    counter = [0]
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            counter[0] += 1

    th = threading.Thread(target=spin)
    th.start()
    time.sleep(0.01)
    c0 = counter[0]
    t0 = time.perf_counter()
    v.step(a)
    during = counter[0] - c0
    elapsed = time.perf_counter() - t0
    stop.set()
    th.join()
    # With the GIL held for the whole call the other thread could not count at all while it
    # runs (apart from one switch interval at the start).
    assert elapsed > 0.02 or single > 0.02, "step too short to judge"
    assert during > 1000, during


def test_reference_actions_shapes_oracle_counts_and_bad_name() -> None:
    n, k = 64, 3
    v = marlui.vector_env(num_envs=n, endpoint_noise=False, iad=k)
    v.reset(seed=3)
    for policy in ("static", "random", "oracle"):
        a = v.reference_actions(policy)
        assert set(a) == {"interface", "user"}
        assert a["interface"].shape == (n, 3) and a["interface"].dtype == np.int64
        assert a["user"].shape == (n,) and a["user"].dtype == np.int64
        for i in range(n):
            assert v.single_action_space("interface").contains(a["interface"][i])
            assert v.single_action_space("user").contains(a["user"][i])
    assert (v.reference_actions()["interface"] == 0).all(), "static by default"
    # Oracle + scripted user: every episode ends in exactly k user actions.
    for cycle in range(k):
        v.step(v.reference_actions("oracle"))
        assert v.turn == "user"
        _, _, term, trunc, infos = v.step(v.reference_actions("oracle"))
        assert not trunc["user"].any()
        assert term["user"].all() == (cycle == k - 1)
        assert not term["user"].any() or cycle == k - 1
    assert infos["success"].all() and (infos["n_actions"] == k).all()
    with pytest.raises(ValueError, match="'static', 'random' or 'oracle'"):
        v.reference_actions("greedy")
    m = marlui.vector_env("out_of_reach", num_envs=4)
    m.reset(seed=0)
    a = m.reference_actions("oracle")
    assert a["user_motor"].shape == (4, 3) and a["user_motor"].dtype == np.float32
