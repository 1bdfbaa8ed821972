"""A Stable-Baselines3 ``VecEnv`` over :class:`marlui.VectorEnv` (needs stable-baselines3).

:class:`BatchedVecEnv` is the batched counterpart of ``DummyVecEnv`` over ``num_envs`` copies
of a single-agent view (``marlui.interface_env`` or ``marlui.user_env`` wrapped in SB3's
``Monitor``): one SB3 step is one cycle of every environment in a few batched Rust calls into
reused buffers (:meth:`marlui.VectorEnv.step_into`), the fixed partner's turns included:

* ``agent="interface"``: the learner's interface turn, then the scripted user's
  (``VectorEnv.reference_actions``), then the scripted motor level's with
  ``learned_motor=True``. Observations ``(n, obs_dim("interface"))``.
* ``agent="user"``: the learner's user turn (then the scripted motor's), then the fixed
  interface policy's turn (``"static"``, ``"random"`` — from the vector env's own seeded
  generator — or ``"oracle"``), as ``UserEnv`` plays it. After a reset the interface has
  already acted.

SB3's conventions: finished environments reset at once; ``dones`` is terminated or
truncated; ``infos[i]`` of a finished environment holds ``terminal_observation`` (the
learner's observation of the final state), ``TimeLimit.truncated`` (truncated and not
terminated), ``episode`` (``{"r", "l", "t"}`` as ``Monitor`` writes) and the episode metrics
``n_actions``, ``task_time`` and ``success``; the infos of running environments are empty.
Rewards are the learner's. ``seed(s)`` takes effect at the next ``reset`` (environment ``i``
gets a seed derived from ``(s, i)``, see ``VectorEnv.reset``).

There are no per-environment Python objects: ``get_attr`` reads the attribute of one
single-agent view of the same settings (identical for every environment), ``set_attr`` and
``env_method`` on a subset of the environments raise ``NotImplementedError``; ``env_method``
on all of them calls the ``VectorEnv`` method once (e.g. ``set_curriculum_mean``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from marlui.single import INTERFACE_POLICIES
from marlui.vector import VectorEnv

AGENTS = ("interface", "user")


class BatchedVecEnv(VecEnv):
    """``num_envs`` single-agent views of ``task`` for ``agent``, stepped in batches."""

    def __init__(
        self,
        agent: str,
        task: str = "character_creation",
        num_envs: int = 1,
        interface_policy: str = "static",
        **config: Any,
    ) -> None:
        if agent not in AGENTS:
            raise ValueError(f"agent must be one of {AGENTS}, got {agent!r}")
        if agent == "user" and interface_policy not in INTERFACE_POLICIES:
            raise ValueError(
                f"interface_policy must be one of {INTERFACE_POLICIES}, "
                f"got {interface_policy!r}"
            )
        self.venv = VectorEnv(task, num_envs, **config)
        self.agent = agent
        self.task = task
        self.interface_policy = interface_policy if agent == "user" else None
        self._config = dict(config)
        self._view: gym.Env[Any, Any] | None = None
        self._learned = "user_motor" in self.venv.agents
        n = self.venv.num_envs
        self.buf = self.venv.buffers()
        self._rews = np.zeros(n, np.float32)
        self._term = np.zeros(n, np.bool_)
        self._trunc = np.zeros(n, np.bool_)
        self._ep_ret = np.zeros(n, np.float64)
        self._ep_len = np.zeros(n, np.int64)
        self._t0 = time.time()
        self._actions: np.ndarray | None = None
        super().__init__(
            n,
            self.venv.single_observation_space(agent),
            self.venv.single_action_space(agent),
        )

    # ----------------------------------------------------------------------------------
    # Stepping

    def _partner(self, policy: str = "static") -> None:
        """The acting partner's turn with its reference action (scripted user or motor,
        or the fixed interface)."""
        self.venv.step_into(self.venv.reference_actions(policy), self.buf, self.agent)

    def _finish_cycle(self) -> None:
        """After the learner's turn: the scripted turns up to the end of the cycle, whose
        rewards and flags are kept."""
        if self._learned:
            self._partner()  # the scripted motor level ends the cycle
        b = self.buf
        np.copyto(self._rews, b.rewards[self.agent])
        np.copyto(self._term, b.terminations)
        np.copyto(self._trunc, b.truncations)

    def reset(self) -> VecEnvObs:
        """Resets every environment (seeded from ``seed()`` if it was called); the user's
        view starts after the interface's first action."""
        seed = self._seeds[0]
        self.venv.reset_into(self.buf, None if seed is None else int(seed))
        self._reset_seeds()
        self._reset_options()
        if self.agent == "user":
            self._partner(str(self.interface_policy))
        self._ep_ret[:] = 0.0
        self._ep_len[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self.buf.obs[self.agent].copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Stores the learner's actions (``(n,)`` user slots or ``(n, L)`` interface)."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """One cycle of every environment; see the module docs for the conventions."""
        if self._actions is None:
            raise RuntimeError("step_wait without step_async")
        actions, self._actions = self._actions, None
        v, b, agent = self.venv, self.buf, self.agent
        v.step_into({agent: actions}, b, agent)
        if agent == "interface":
            self._partner()  # the scripted user
        self._finish_cycle()
        rews = self._rews.copy()
        dones = self._term | self._trunc
        self._ep_ret += rews
        self._ep_len += 1
        idx = np.flatnonzero(dones)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if idx.size:
            final = b.final_obs[agent]
            t = round(time.time() - self._t0, 6)
            for i in idx.tolist():
                term = bool(self._term[i])
                infos[i] = {
                    "n_actions": int(b.n_actions[i]),
                    "task_time": float(b.task_time[i]),
                    "success": bool(b.success[i]),
                    "terminal_observation": final[i].copy(),
                    "TimeLimit.truncated": bool(self._trunc[i]) and not term,
                    "episode": {
                        "r": round(float(self._ep_ret[i]), 6),
                        "l": int(self._ep_len[i]),
                        "t": t,
                    },
                }
            self._ep_ret[idx] = 0.0
            self._ep_len[idx] = 0
        if agent == "user":
            # The interface opens the next cycle (of the new episode where one ended).
            v.step_into(v.reference_actions(str(self.interface_policy)), b)
        return b.obs[agent].copy(), rews, dones, infos

    def close(self) -> None:
        """Releases the vector env."""
        self.venv.close()

    # ----------------------------------------------------------------------------------
    # Attributes and methods of the environments

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def _single_view(self) -> gym.Env[Any, Any]:
        if self._view is None:
            import marlui

            if self.agent == "interface":
                self._view = marlui.interface_env(self.task, **self._config)
            else:
                self._view = marlui.user_env(
                    self.task, str(self.interface_policy), **self._config
                )
        return self._view

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the single-agent view (the same for every environment);
        ``AttributeError`` when it has none."""
        idx = self._indices(indices)
        if attr_name == "render_mode":
            return [None for _ in idx]
        value = getattr(self._single_view(), attr_name)
        return [value for _ in idx]

    def set_attr(
        self, attr_name: str, value: Any, indices: VecEnvIndices = None
    ) -> None:
        """Not supported: the environments are Rust state without Python attributes."""
        raise NotImplementedError(
            f"BatchedVecEnv.set_attr({attr_name!r}): the batched environments have no "
            "per-environment Python attributes (use DummyVecEnv for that)"
        )

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Calls ``VectorEnv.<method_name>`` once for all environments (only ``indices``
        covering every environment); returns its result per environment."""
        idx = self._indices(indices)
        if sorted(idx) != list(range(self.num_envs)):
            raise NotImplementedError(
                f"BatchedVecEnv.env_method({method_name!r}) on a subset of the "
                "environments: the batched environments move together"
            )
        if method_name.startswith("_") or not callable(
            getattr(self.venv, method_name, None)
        ):
            raise AttributeError(f"VectorEnv has no method {method_name!r}")
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(
        self,
        wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]],
        indices: VecEnvIndices = None,
    ) -> list[bool]:
        """No Gymnasium wrappers (the adapter itself writes ``Monitor``'s ``episode``)."""
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering."""
        return [None for _ in range(self.num_envs)]


def batched_env(
    agent: str,
    task: str,
    num_envs: int,
    interface_policy: str = "static",
    seed: int | None = None,
    config: dict[str, Any] | None = None,
) -> BatchedVecEnv:
    """A :class:`BatchedVecEnv`, seeded for its first ``reset`` when ``seed`` is given."""
    env = BatchedVecEnv(agent, task, num_envs, interface_policy, **(config or {}))
    if seed is not None:
        env.seed(seed)
    return env


__all__ = ["BatchedVecEnv", "batched_env"]
