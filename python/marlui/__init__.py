"""MARLUI environments: a user agent and an interface agent, turn by turn, on point-and-click
UIs (thesis ch. "Multi-Agent Reinforcement Learning for Goal-Agnostic Adaptive User
Interfaces"), simulated in Rust.

* :func:`parallel_env` — PettingZoo ``ParallelEnv``
* :func:`env` — PettingZoo ``AECEnv``
* :func:`vector_env` — many environments per call over numpy arrays
* :func:`user_env`, :func:`interface_env` — Gymnasium single-agent views
"""

from __future__ import annotations

from typing import Any

from marlui import _native
from marlui.aec import MarluiAECEnv
from marlui.parallel import MarluiParallelEnv
from marlui.single import InterfaceEnv, UserEnv
from marlui.vector import VecBuffers, VectorEnv

__all__ = [
    "InterfaceEnv",
    "MarluiAECEnv",
    "MarluiParallelEnv",
    "UserEnv",
    "VecBuffers",
    "VectorEnv",
    "env",
    "interface_env",
    "parallel_env",
    "tasks",
    "user_env",
    "vector_env",
]


def tasks() -> list[str]:
    """The task names."""
    return list(_native.tasks())


def parallel_env(task: str = "character_creation", **config: Any) -> MarluiParallelEnv:
    """A PettingZoo ``ParallelEnv`` of ``task``; ``config`` sets sizes and user parameters."""
    return MarluiParallelEnv(task=task, **config)


def env(task: str = "character_creation", **config: Any) -> MarluiAECEnv:
    """A PettingZoo ``AECEnv`` of ``task`` (turn order interface → user → user_motor)."""
    return MarluiAECEnv(task=task, **config)


def vector_env(
    task: str = "character_creation", num_envs: int = 1, **config: Any
) -> VectorEnv:
    """``num_envs`` environments stepped in one call (numpy in, numpy out, GIL released)."""
    return VectorEnv(task=task, num_envs=num_envs, **config)


def user_env(
    task: str = "character_creation", interface_policy: str = "static", **config: Any
) -> UserEnv:
    """Gymnasium view: the user learns against a fixed interface policy."""
    return UserEnv(task=task, interface_policy=interface_policy, **config)


def interface_env(task: str = "character_creation", **config: Any) -> InterfaceEnv:
    """Gymnasium view: the interface learns against the scripted user."""
    return InterfaceEnv(task=task, **config)
