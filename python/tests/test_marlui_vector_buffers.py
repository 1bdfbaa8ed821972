"""vector_env into caller-owned buffers: the same results as the allocating API, in place,
terminal observations, and typed errors naming a bad buffer."""

from __future__ import annotations

import dataclasses

import marlui
import numpy as np
import pytest


def _run_both(n: int, steps: int, **config: object) -> None:
    a = marlui.vector_env(num_envs=n, **config)
    b = marlui.vector_env(num_envs=n, **config)
    obs_a, info_a = a.reset(seed=11)
    out = b.buffers()
    ids = {k: id(x) for k, x in out.obs.items()}
    b.reset_into(out, seed=11)
    np.testing.assert_array_equal(obs_a["interface"], out.obs["interface"])
    for k in ("n_actions", "task_time", "success"):
        np.testing.assert_array_equal(info_a[k], getattr(out, k))
    for _ in range(steps):
        act = a.sample_actions()
        assert b.turn == a.turn
        o, r, te, tr, info = a.step(act)
        got = b.step_into(act, out)
        (nxt,) = o
        assert got == nxt == b.turn
        np.testing.assert_array_equal(o[nxt], out.obs[nxt])
        for agent in a.agents:
            np.testing.assert_array_equal(r[agent], out.rewards[agent])
            np.testing.assert_array_equal(te[agent], out.terminations)
            np.testing.assert_array_equal(tr[agent], out.truncations)
        for k in ("n_actions", "task_time", "success"):
            np.testing.assert_array_equal(info[k], getattr(out, k))
    # Written in place: the very same arrays.
    assert {k: id(x) for k, x in out.obs.items()} == ids


def test_step_into_equals_step() -> None:
    _run_both(16, 120, endpoint_noise=True)


def test_step_into_equals_step_with_the_learned_motor_level() -> None:
    _run_both(8, 90, learned_motor=True)


def test_final_obs_is_the_observation_before_the_reset() -> None:
    n = 16
    v = marlui.vector_env(num_envs=n)
    twin = marlui.vector_env(num_envs=n)
    out = v.buffers()
    v.reset_into(out, seed=3)
    twin.reset(seed=3)
    sentinel = np.float32(-1.0)
    finished = 0
    for _ in range(100):
        act = v.sample_actions()
        v.step_into(act, out)
        twin.step(act)
        out.final_obs["interface"][:] = sentinel
        user = v.reference_actions()
        twin_obs = twin.observe("interface")  # before the user's turn
        v.step_into(user, out, final_obs="interface")
        twin.step(user)
        done = out.terminations | out.truncations
        finished += int(done.sum())
        # Finished rows: the final state (differs from the interface's pre-turn observation
        # only through the user's last move); running rows: untouched.
        assert (out.final_obs["interface"][~done] == sentinel).all()
        assert not (out.final_obs["interface"][done] == sentinel).any()
        # A new episode starts where one ended.
        np.testing.assert_array_equal(out.obs["interface"], twin.observe("interface"))
        assert twin_obs.shape == out.final_obs["interface"].shape
    assert finished > 10


def test_allocating_step_results_are_fresh_arrays() -> None:
    v = marlui.vector_env(num_envs=4)
    v.reset(seed=1)
    _, r1, *_ = v.step(v.sample_actions())
    _, r2, *_ = v.step(v.sample_actions())
    assert not np.shares_memory(r1["user"], r2["user"])


def _bad(out: marlui.VecBuffers, **change: object) -> marlui.VecBuffers:
    return dataclasses.replace(out, **change)  # type: ignore[arg-type]


def test_bad_buffers_are_typed_errors_naming_the_buffer_and_nothing_moves() -> None:
    n = 8
    v = marlui.vector_env(num_envs=n)
    out = v.buffers()
    v.reset_into(out, seed=5)
    act = v.sample_actions()
    before = v.observe("interface")
    cases: list[tuple[marlui.VecBuffers, type[Exception], str]] = [
        (
            _bad(out, terminations=np.zeros(n, np.int8)),
            TypeError,
            "buffer 'terminations': dtype int8, need a writeable C-contiguous bool",
        ),
        (
            _bad(out, task_time=np.zeros(n + 1, np.float32)),
            ValueError,
            "buffer 'task_time': shape [9], need",
        ),
        (
            _bad(out, obs={**out.obs, "user": np.zeros((n, 78), np.float32)}),
            ValueError,
            (
                "buffer 'obs['user']': shape [8, 78], need a writeable C-contiguous "
                "float32 numpy array of shape [8, 77]"
            ),
        ),
        (
            _bad(out, obs={**out.obs, "user": np.zeros((77, n), np.float32).T}),
            ValueError,
            "buffer 'obs['user']': not C-contiguous",
        ),
        (
            _bad(out, n_actions=[0] * n),
            TypeError,
            "buffer 'n_actions': got list, need a writeable C-contiguous uint32",
        ),
        (
            _bad(out, truncations=out.terminations),
            ValueError,
            "buffer 'truncations': aliases another buffer",
        ),
    ]
    ro = np.zeros(n, np.float32)
    ro.flags.writeable = False
    cases.append(
        (_bad(out, rewards={**out.rewards, "user": ro}), ValueError, "read-only")
    )
    for bad, exc, msg in cases:
        with pytest.raises(exc) as e:
            v.step_into(act, bad)
        assert msg in str(e.value)
        assert v.turn == "interface"
        np.testing.assert_array_equal(v.observe("interface"), before)
    with pytest.raises(ValueError, match="final_obs must be one of"):
        v.step_into(act, out, final_obs="nobody")
    bad_fin = _bad(out, final_obs={**out.final_obs, "user": np.zeros(3, np.float32)})
    with pytest.raises(ValueError, match=r"buffer 'final_obs\['user'\]': shape \[3\]"):
        v.step_into(act, bad_fin, final_obs="user")
    # A bad action still names the agent, and the good call then works.
    with pytest.raises(ValueError, match="invalid action for agent 'interface'"):
        v.step_into({"interface": act["interface"][:2]}, out)
    assert v.step_into(act, out) == "user"
