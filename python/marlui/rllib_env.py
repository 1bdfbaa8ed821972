"""RLlib ``MultiAgentEnv`` over one MARLUI environment (needs ``pip install "./python[train]"``).

Turn-based, in the thesis's order: the observation dict holds only the agent whose turn it is
(interface, then user, then user_motor with the learned motor level), so RLlib asks only that
agent for an action. Rewards come when a cycle ends (after the motor step) for every agent;
RLlib credits an agent's reward to its last action. ``terminateds``/``truncateds`` carry
``"__all__"``; the last step has every agent's flag and final observation. The episode's metrics go into the
info of the acting agent on the final step (``n_actions``, ``success``, ``task_time``,
``initial_differences``), which the training callback reads.

``config`` (RLlib's ``env_config``): ``task`` (default ``character_creation``) and any
environment key of ``crates/marlui-env/README.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from marlui import _native
from marlui._spaces import fresh_seed, make_space, obs_space


class MarluiMultiAgentEnv(MultiAgentEnv):
    """One MARLUI task for RLlib's multi-agent env runners (see the module doc)."""

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        super().__init__()
        cfg = dict(config or {})
        self.task = str(cfg.pop("task", "character_creation"))
        # RLlib's EnvContext adds worker_index / vector_index attributes, not keys.
        self._env = _native.Env(self.task, cfg)
        self.possible_agents = list(self._env.agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = {
            a: obs_space(self._env.obs_dim(a)) for a in self.possible_agents
        }
        self.action_spaces = {
            a: make_space(self._env.action_space_spec(a)) for a in self.possible_agents
        }
        self._seeded = False
        self._curriculum: float | None = None

    def set_curriculum_mean(self, mean: float | None) -> None:
        """The curriculum mean for the following resets (``None`` = uniform)."""
        self._curriculum = mean
        self._env.set_curriculum_mean(mean)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is None and not self._seeded:
            seed = fresh_seed()
        self._seeded = True
        iad = None if options is None else options.get("iad")
        self._env.reset(seed, iad)
        agent = self._env.phase
        return {agent: self._env.observe(agent)}, {}

    def step(
        self, action_dict: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, Any],
    ]:
        env = self._env
        agent = env.phase
        env.act(agent, action_dict[agent])
        nxt = env.phase
        if (
            nxt is None
        ):  # episode over: everyone gets the last cycle's reward and the flags
            term, trunc = env.terminated, env.truncated
            rew = {a: env.reward(a) for a in self.possible_agents}
            flags_t = {a: term for a in self.possible_agents}
            flags_u = {a: trunc for a in self.possible_agents}
            flags_t["__all__"] = term
            flags_u["__all__"] = trunc
            # Every agent's last observation (RLlib bootstraps a truncated agent's value).
            obs = {a: env.observe(a) for a in self.possible_agents}
            return obs, rew, flags_t, flags_u, {agent: {"episode": env.info()}}
        if nxt == "interface":  # a cycle ended: rewards for every agent
            rew = {a: env.reward(a) for a in self.possible_agents}
        else:
            rew = {}
        return (
            {nxt: env.observe(nxt)},
            rew,
            {"__all__": False},
            {"__all__": False},
            {},
        )
