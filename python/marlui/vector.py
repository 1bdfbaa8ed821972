"""Batched stepping: many environments per call, numpy arrays in and out, the GIL released
while Rust steps them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from marlui import _native
from marlui._spaces import fresh_seed, make_space, obs_space


@dataclass(frozen=True, eq=False)
class VecBuffers:
    """Preallocated output arrays of :meth:`VectorEnv.step_into` / :meth:`VectorEnv.reset_into`
    (from :meth:`VectorEnv.buffers`, or the caller's own with these shapes and dtypes: each
    C-contiguous, writeable, none sharing memory with another). Rust writes into them in
    place; a call overwrites the previous call's values, so copy what must be kept.

    * ``obs[agent]`` ``(n, obs_dim)`` float32 per agent: a call writes only the array of
      the agent whose turn is next (``VectorEnv.turn`` after the call).
    * ``final_obs[agent]`` ``(n, obs_dim)`` float32: with ``step_into(..., final_obs=agent)``
      the rows of environments whose episode that call ended get ``agent``'s observation of
      the final state (before the auto-reset); other rows are left as they are.
    * ``rewards[agent]`` ``(n,)`` float32 (``"user_motor"`` only with ``learned_motor``).
    * ``terminations``, ``truncations``, ``success`` ``(n,)`` bool; ``n_actions`` ``(n,)``
      uint32; ``task_time`` ``(n,)`` float32 (the info fields of ``step``).
    """

    obs: dict[str, np.ndarray]
    final_obs: dict[str, np.ndarray]
    rewards: dict[str, np.ndarray]
    terminations: np.ndarray
    truncations: np.ndarray
    n_actions: np.ndarray
    task_time: np.ndarray
    success: np.ndarray

    def _kwargs(self, obs_agent: str) -> dict[str, Any]:
        try:
            obs = self.obs[obs_agent]
        except KeyError:
            raise ValueError(
                f"buffers: obs has no array for agent '{obs_agent}', whose observations "
                "this call writes"
            ) from None
        kw: dict[str, Any] = {
            "obs": obs,
            "rewards_interface": self.rewards["interface"],
            "rewards_user": self.rewards["user"],
            "terminations": self.terminations,
            "truncations": self.truncations,
            "n_actions": self.n_actions,
            "task_time": self.task_time,
            "success": self.success,
        }
        if "user_motor" in self.rewards:
            kw["rewards_motor"] = self.rewards["user_motor"]
        return kw


class VectorEnv:
    """``num_envs`` copies of one task.

    * ``reset(seed)`` → ``(obs, infos)``; ``step(actions)`` →
      ``(obs, rewards, terminations, truncations, infos)``. ``actions``, ``obs``, ``rewards``,
      ``terminations`` and ``truncations`` are dicts keyed by agent whose values are arrays
      with the environment on the first axis: interface ``(n, L)`` int, user ``(n,)`` int,
      user_motor ``(n, 3)`` float32; observations ``(n, d)`` float32.
    * ``obs`` holds only the agent whose turn is next (RLlib's turn-based convention: after
      ``reset`` the interface, after the interface's turn the user, …);
      ``observe(agent)`` returns any agent's current observations.
    * ``infos`` holds ``n_actions``, ``task_time`` and ``success`` arrays ``(n,)``.
    * Finished environments reset at once: their row of ``obs`` is the first observation of
      the new episode; rewards, flags and ``infos`` describe the finished one.
    * Turn-based, in the thesis's order: each ``step`` is one agent's turn in every
      environment (interface, user, then user_motor with ``learned_motor=True``), so the user
      always acts on the UI the interface has just set. ``turn`` names the agent whose array
      the next ``step`` reads (only that key is needed; others are ignored). Rewards come on
      the turn that ends a cycle and are 0 otherwise; one call = ``num_envs`` agent-steps.
    * ``reset(seed=s)`` gives environment ``i`` a seed derived from ``(s, i)``, so a run is
      reproducible; ``sample_actions()`` draws from the vector env's own seeded generator.
    * Zero-copy stepping for trainers that own their buffers: ``out = v.buffers()`` once,
      then ``v.reset_into(out, seed)`` and ``v.step_into(actions, out)`` write the same
      results as ``reset`` / ``step`` into ``out``'s arrays in place (no allocation per
      call); see :class:`VecBuffers`.
    """

    def __init__(
        self, task: str = "character_creation", num_envs: int = 1, **config: Any
    ) -> None:
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, (int, np.integer))
            or not 1 <= num_envs < 2**63
        ):
            msg = f"num_envs must be a positive integer, got {num_envs!r}"
            raise ValueError(msg)
        self._native = _native.VecEnv(task, int(num_envs), config)
        self.task = task
        self.num_envs = int(num_envs)
        self.agents: list[str] = list(self._native.agents)
        self.possible_agents = list(self.agents)
        self.single_action_spaces = {
            a: make_space(self._native.action_space_spec(a)) for a in self.agents
        }
        self.single_observation_spaces = {
            a: obs_space(self._native.obs_dim(a)) for a in self.agents
        }
        self._shapes: dict[str, tuple[int, ...]] = {
            "interface": (self.num_envs, *self.single_action_spaces["interface"].shape),
            "user": (self.num_envs,),
            "user_motor": (self.num_envs, 3),
        }
        self._seeded = False

    def single_action_space(self, agent: str) -> spaces.Space[Any]:
        """One environment's action space for ``agent``."""
        return self.single_action_spaces[agent]

    def single_observation_space(self, agent: str) -> spaces.Space[Any]:
        """One environment's observation space for ``agent``."""
        return self.single_observation_spaces[agent]

    @property
    def turn(self) -> str:
        """The agent whose actions the next ``step`` applies."""
        return str(self._native.turn)

    def reset(
        self, seed: int | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Resets every environment (first reset without a seed draws one from OS entropy)."""
        if seed is None and not self._seeded:
            seed = fresh_seed()
        self._seeded = True
        return self._native.reset(seed)

    def _array(
        self, actions: Mapping[str, Any], agent: str, integer: bool
    ) -> np.ndarray:
        if agent not in actions:
            raise ValueError(
                f"invalid action for agent '{agent}': missing; expected an array of shape "
                f"{self._shapes[agent]} of elements of {self.single_action_spaces[agent]}"
            )
        a = actions[agent]
        want = np.int64 if integer else np.float32
        if type(a) is np.ndarray and a.dtype == want and a.flags.c_contiguous:
            arr = a
        else:
            arr = np.asarray(a)
            ok = arr.dtype.kind in ("iu" if integer else "fiu")
            if not ok:
                raise ValueError(
                    f"invalid action for agent '{agent}': dtype {arr.dtype}; expected "
                    f"{'integers' if integer else 'floats'} of shape {self._shapes[agent]} "
                    f"from {self.single_action_spaces[agent]}"
                )
            arr = np.ascontiguousarray(arr, dtype=want)
        if arr.shape != self._shapes[agent]:
            raise ValueError(
                f"invalid action for agent '{agent}': shape {arr.shape}; expected "
                f"{self._shapes[agent]} of elements of {self.single_action_spaces[agent]}"
            )
        return arr

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        dict[str, np.ndarray],
        dict[str, np.ndarray],
    ]:
        """One turn of every environment; ``ValueError`` names the agent (and environment) of
        a bad action, and then no environment has moved."""
        turn = self._native.turn
        if turn == "interface":
            return self._native.step(interface=self._array(actions, turn, True))
        if turn == "user":
            return self._native.step(user=self._array(actions, turn, True))
        return self._native.step(motor=self._array(actions, turn, False))

    def buffers(self) -> VecBuffers:
        """Fresh zeroed output arrays for :meth:`step_into` / :meth:`reset_into` (allocate
        once, reuse for every call)."""
        n = self.num_envs
        dims = {a: int(self._native.obs_dim(a)) for a in self.agents}
        return VecBuffers(
            obs={a: np.zeros((n, d), np.float32) for a, d in dims.items()},
            final_obs={a: np.zeros((n, d), np.float32) for a, d in dims.items()},
            rewards={a: np.zeros(n, np.float32) for a in self.agents},
            terminations=np.zeros(n, np.bool_),
            truncations=np.zeros(n, np.bool_),
            n_actions=np.zeros(n, np.uint32),
            task_time=np.zeros(n, np.float32),
            success=np.zeros(n, np.bool_),
        )

    def reset_into(self, out: VecBuffers, seed: int | None = None) -> None:
        """:meth:`reset` into ``out`` (writes ``out.obs["interface"]``; rewards 0, flags
        false, the info fields of the new episodes)."""
        if seed is None and not self._seeded:
            seed = fresh_seed()
        self._native.reset_into(**out._kwargs("interface"), seed=seed)
        self._seeded = True

    def step_into(
        self,
        actions: Mapping[str, Any],
        out: VecBuffers,
        final_obs: str | None = None,
    ) -> str:
        """:meth:`step` into ``out``'s arrays, zero-copy; returns the agent whose
        observations were written (``out.obs[that agent]``, the new ``turn``).

        ``final_obs=agent`` also writes ``agent``'s observation of the final state of every
        environment the step finished into ``out.final_obs[agent]`` (the terminal
        observation of single-agent APIs). A bad action is a ``ValueError`` as in
        :meth:`step`; a buffer of the wrong type or dtype a ``TypeError``, of the wrong
        shape, layout, read-only or sharing memory with another a ``ValueError``, each
        naming the buffer and what it must be; then no environment has moved."""
        turn = self._native.turn
        nxt = self._native.next_turn
        kw = out._kwargs(nxt)
        if final_obs is not None:
            if final_obs not in out.final_obs:
                raise ValueError(
                    f"final_obs must be one of {sorted(out.final_obs)}, got {final_obs!r}"
                )
            kw["final_agent"] = final_obs
            kw["final_obs"] = out.final_obs[final_obs]
        if turn == "interface":
            kw["interface"] = self._array(actions, turn, True)
        elif turn == "user":
            kw["user"] = self._array(actions, turn, True)
        else:
            kw["motor"] = self._array(actions, turn, False)
        self._native.step_into(**kw)
        return str(nxt)

    def observe(self, agent: str) -> np.ndarray:
        """``agent``'s current observation of every environment, ``(n, d)`` float32."""
        return self._native.observe(agent)

    def sample_actions(self) -> dict[str, np.ndarray]:
        """Uniformly random valid actions for every agent and environment."""
        return self._native.sample_actions()

    def reference_actions(self, interface: str = "static") -> dict[str, np.ndarray]:
        """The reference policies' actions for every environment, from its current state.

        ``"interface"`` ``(n, L)`` int64 is the ``interface`` policy's action (``"static"``,
        ``"random"`` drawn from the vector env's own seeded generator, or ``"oracle"``, which
        reads the goal); ``"user"`` ``(n,)`` int64 is the scripted user's target slot and,
        with ``learned_motor=True``, ``"user_motor"`` ``(n, 3)`` float32 the scripted motor
        action. Only the array of the acting agent (``turn``) is meaningful, because the
        scripted user reads the UI as it is now: call once per ``step`` and pass the result
        on, e.g. ``v.step(v.reference_actions("oracle"))``. An unknown name raises
        ``ValueError``.
        """
        return self._native.reference_actions(interface)

    def set_curriculum_mean(self, mean: float | None) -> None:
        """Curriculum hook for every environment (takes effect at each one's next reset)."""
        self._native.set_curriculum_mean(mean)

    def close(self) -> None:
        """Nothing to release."""
