"""Trained policies without Ray or torch: numpy MLP inference from an exported run.

``marlui train`` writes ``RUN_DIR/export/`` with, per trained agent, ``<agent>.npz`` (the
policy network's weights) and one ``meta.json`` describing them, plus ``interface.onnx`` for
other runtimes. This module reads the ``.npz``/``meta.json`` pair with numpy alone, so the
light install (``pip install ./python``) can run a trained interface:

>>> policy = load_interface_policy("runs/cc")  # doctest: +SKIP
>>> actions = policy.act(obs)  # obs: (N, obs_dim) float32 -> (N, len(nvec)) int64

``meta.json`` (``format`` = 1)::

    {"format": 1, "task": "character_creation", "env_config": {...},
     "agents": {"interface": {"obs_dim": 45, "action": {"kind": "multi_discrete",
                                                       "nvec": [16, 16, 16]},
                              "hidden": [256, 256], "activation": "relu",
                              "weights": "interface.npz", "onnx": "interface.onnx"},
                "user": {...}}}

``<agent>.npz`` holds ``w0, b0, …, wK, bK`` with ``w_i`` of shape ``(in, out)``: hidden layers
``h = act(h @ w_i + b_i)``, the last layer gives the logits (the concatenated heads of a
``MultiDiscrete``, one block of ``nvec[j]`` per head; one block of ``n`` for ``Discrete``).
Actions are the argmax of each head (deterministic). ``user_motor`` (a ``Box``) logits are
``(mean, log_std)`` of a diagonal Gaussian; its action is the mean clipped to the box.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

META_FORMAT = 1
EXPORT_DIR = "export"
META_FILE = "meta.json"

__all__ = [
    "EXPORT_DIR",
    "META_FILE",
    "InterfacePolicy",
    "MlpPolicy",
    "PolicyLoadError",
    "load_interface_policy",
    "load_policy",
    "read_meta",
]


class PolicyLoadError(ValueError):
    """A policy spec that names no valid export (missing files, wrong format, bad shapes)."""


@runtime_checkable
class InterfacePolicy(Protocol):
    """Observation-only interface policy: batched interface observations ``(N, obs_dim)``
    float32 → batched actions ``(N, len(nvec))`` int64, deterministic."""

    obs_dim: int

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a batch of observations (a single ``(obs_dim,)`` row is accepted and
        gives a single ``(len(nvec),)`` action)."""
        ...


_ACTIVATIONS = {
    "relu": lambda x: np.maximum(x, 0.0, out=x),
    "tanh": lambda x: np.tanh(x, out=x),
    "linear": lambda x: x,
}


class MlpPolicy:
    """A feed-forward policy network evaluated with numpy (float32)."""

    def __init__(
        self,
        weights: list[tuple[np.ndarray, np.ndarray]],
        activation: str,
        action: dict[str, Any],
        agent: str = "interface",
        meta: dict[str, Any] | None = None,
    ) -> None:
        if activation not in _ACTIVATIONS:
            raise PolicyLoadError(
                f"unknown activation {activation!r}; expected one of {sorted(_ACTIVATIONS)}"
            )
        if not weights:
            raise PolicyLoadError("a policy network needs at least one layer")
        prev = None
        for i, (w, b) in enumerate(weights):
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise PolicyLoadError(
                    f"layer {i}: weight {w.shape} and bias {b.shape} do not fit together"
                )
            if prev is not None and w.shape[0] != prev:
                raise PolicyLoadError(
                    f"layer {i}: takes {w.shape[0]} inputs, the previous layer gives {prev}"
                )
            prev = w.shape[1]
        self.weights = [
            (np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in weights
        ]
        self.activation = activation
        self.agent = agent
        self.meta = meta or {}
        self.obs_dim = int(self.weights[0][0].shape[0])
        kind = action.get("kind")
        n_out = int(self.weights[-1][0].shape[1])
        if kind == "multi_discrete":
            self.nvec = np.asarray(action["nvec"], dtype=np.int64)
            if int(self.nvec.sum()) != n_out:
                raise PolicyLoadError(
                    f"nvec {self.nvec.tolist()} needs {int(self.nvec.sum())} logits, "
                    f"the network gives {n_out}"
                )
        elif kind == "discrete":
            self.nvec = np.asarray([int(action["n"])], dtype=np.int64)
            if int(action["n"]) != n_out:
                raise PolicyLoadError(f"Discrete({action['n']}) but {n_out} logits")
        elif kind == "box":
            self.nvec = np.zeros(0, dtype=np.int64)
            self.low = np.asarray(action["low"], dtype=np.float32)
            self.high = np.asarray(action["high"], dtype=np.float32)
            if 2 * self.low.size != n_out:
                raise PolicyLoadError(
                    f"Box of {self.low.size} needs {2 * self.low.size}"
                )
        else:
            raise PolicyLoadError(f"unknown action kind {kind!r}")
        self.kind = str(kind)
        self._splits = np.cumsum(self.nvec)[:-1]

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """The network's output for a batch ``(N, obs_dim)`` → ``(N, n_logits)`` float32."""
        h = np.asarray(obs, dtype=np.float32)
        if h.ndim != 2 or h.shape[1] != self.obs_dim:
            raise ValueError(
                f"{self.agent} observations must have shape (N, {self.obs_dim}), "
                f"got {np.shape(obs)}"
            )
        act = _ACTIVATIONS[self.activation]
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(self.weights):
            h = h @ w + b
            if i < last:
                h = act(h)
        return h

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions: argmax per head (``Discrete``: shape ``(N,)``;
        ``MultiDiscrete``: ``(N, heads)``; ``Box``: the clipped mean ``(N, dim)``)."""
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if single:
            x = x[None, :]
        out = self.logits(x)
        if self.kind == "box":
            a = np.clip(out[:, : self.low.size], self.low, self.high)
        else:
            heads = np.split(out, self._splits, axis=1)
            a = np.stack([h.argmax(axis=1) for h in heads], axis=1).astype(np.int64)
            if self.kind == "discrete":
                a = a[:, 0]
        return a[0] if single else a

    def __repr__(self) -> str:
        sizes = [self.obs_dim] + [w.shape[1] for w, _ in self.weights]
        return f"MlpPolicy(agent={self.agent!r}, layers={sizes}, {self.activation})"


def _export_dir(spec: str | Path) -> Path:
    p = Path(spec)
    if p.is_file():
        if p.name == META_FILE or p.suffix in (".npz", ".onnx"):
            return p.parent
        raise PolicyLoadError(
            f"{p}: expected a run directory or its export/{META_FILE}"
        )
    if (p / META_FILE).is_file():
        return p
    if (p / EXPORT_DIR / META_FILE).is_file():
        return p / EXPORT_DIR
    if not p.exists():
        raise PolicyLoadError(f"{p}: no such run directory")
    raise PolicyLoadError(
        f"{p}: no exported policy ({EXPORT_DIR}/{META_FILE} missing; "
        "`marlui train` writes it at the end of a run, `marlui train --export-only` "
        "from the last checkpoint)"
    )


def read_meta(spec: str | Path) -> tuple[Path, dict[str, Any]]:
    """The export directory of ``spec`` (a run directory, its ``export/`` or a file in it)
    and its parsed ``meta.json``."""
    d = _export_dir(spec)
    try:
        meta = json.loads((d / META_FILE).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PolicyLoadError(f"{d / META_FILE}: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != META_FORMAT:
        raise PolicyLoadError(
            f"{d / META_FILE}: not a marlui policy export of format {META_FORMAT}"
        )
    return d, meta


def load_policy(spec: str | Path, agent: str = "interface") -> MlpPolicy:
    """The trained ``agent`` policy (``interface``, ``user`` or ``user_motor``) of a run."""
    d, meta = read_meta(spec)
    agents = meta.get("agents", {})
    if agent not in agents:
        raise PolicyLoadError(
            f"{d}: no exported policy for agent {agent!r} (has {sorted(agents)})"
        )
    m = agents[agent]
    try:
        with np.load(d / m["weights"]) as z:
            n = len(z.files) // 2
            weights = [(z[f"w{i}"], z[f"b{i}"]) for i in range(n)]
    except (OSError, KeyError, ValueError) as e:
        raise PolicyLoadError(f"{d / m.get('weights', '?')}: {e}") from None
    pol = MlpPolicy(weights, m["activation"], m["action"], agent=agent, meta=meta)
    if pol.obs_dim != int(m["obs_dim"]):
        raise PolicyLoadError(
            f"{d}: meta says obs_dim {m['obs_dim']}, the weights take {pol.obs_dim}"
        )
    return pol


def load_interface_policy(spec: str | Path) -> MlpPolicy:
    """The trained interface policy of a run directory (numpy only; see module doc)."""
    return load_policy(spec, "interface")
