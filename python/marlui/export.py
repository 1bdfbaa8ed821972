"""Writing a run's export, ``RUN_DIR/export/`` (the format :mod:`marlui.policy` reads), for
both trainers: ``marlui train`` (RLlib) and ``marlui sb3`` (Stable-Baselines3).

Each trainer hands over, per agent, its actor's ``Linear`` layers as ``(W, b)`` with ``W`` of
shape ``(in, out)`` and a torch function from observations to the actor's logits. The export
then checks that numpy inference (:class:`marlui.policy.MlpPolicy`) reproduces those logits,
writes ``<agent>.npz``, ``interface.onnx`` (input ``obs`` ``[N, obs_dim]``, output ``logits``)
and ``meta.json``, and replaces ``export/`` in one rename, so a reader never sees half of one.
Needs torch (the train extra).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from marlui.policy import EXPORT_DIR, META_FILE, META_FORMAT, MlpPolicy

#: float32 on both sides, summed in different orders: 1e-4 absolute for logits of order 1,
#: relative to the largest logit beyond that (a peaked policy reaches hundreds, where one
#: float32 step is 3e-5)
TOLERANCE = 1e-4


class ExportError(ValueError):
    """The numpy network does not reproduce the trained module (a layer was missed)."""


@dataclass
class ActorExport:
    """One agent's actor: its layers, spaces and sizes, the torch logits to check, and the
    torch module that holds its parameters (traced into the ONNX file)."""

    layers: list[tuple[np.ndarray, np.ndarray]]
    obs_dim: int
    action: dict[str, Any]
    hidden: list[int]
    activation: str
    logits: Callable[[Any], Any]
    module: Any


def action_meta(space: Any) -> dict[str, Any]:
    """``meta.json``'s description of a Gymnasium action space."""
    from gymnasium import spaces

    if isinstance(space, spaces.Discrete):
        return {"kind": "discrete", "n": int(space.n)}
    if isinstance(space, spaces.MultiDiscrete):
        return {"kind": "multi_discrete", "nvec": [int(n) for n in space.nvec]}
    if isinstance(space, spaces.Box):
        return {"kind": "box", "low": space.low.tolist(), "high": space.high.tolist()}
    raise ExportError(f"cannot export a policy over the action space {space}")


def linear_layers(modules: list[Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ``torch.nn.Linear`` layers inside ``modules``, in order, as ``(W, b)``."""
    import torch

    return [
        (m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy())
        for mod in modules
        for m in mod.modules()
        if isinstance(m, torch.nn.Linear)
    ]


def write_export(
    out: Path,
    task: str,
    env_config: dict[str, Any],
    actors: dict[str, ActorExport],
    extra: dict[str, Any] | None = None,
) -> Path:
    """Writes ``out/export`` for ``actors`` (agent → actor) and returns its path.
    ``meta.json``'s top-level ``obs_dim`` and ``action_nvec`` describe the task's interface
    (also for an export without one); ``extra`` adds keys (e.g. the trainer)."""
    import torch

    from marlui import _native

    d = out / EXPORT_DIR
    tmp = out / (EXPORT_DIR + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    agents: dict[str, Any] = {}
    x_rng = np.random.default_rng(0)
    for agent, a in actors.items():
        np.savez(
            tmp / f"{agent}.npz",
            **{
                k: v
                for i, (w, b) in enumerate(a.layers)
                for k, v in ((f"w{i}", w), (f"b{i}", b))
            },
        )
        pol = MlpPolicy(a.layers, a.activation, a.action, agent=agent)
        x = x_rng.random((256, a.obs_dim), dtype=np.float32)
        with torch.no_grad():
            ref = a.logits(torch.from_numpy(x)).cpu().numpy()
        err = float(np.abs(pol.logits(x) - ref).max())
        tol = TOLERANCE * max(1.0, float(np.abs(ref).max()))
        if not err < tol:
            raise ExportError(
                f"export of {agent}: numpy logits differ from torch by {err:.3g} "
                f"(tolerance {tol:.3g})"
            )
        m = {
            "obs_dim": a.obs_dim,
            "action": a.action,
            "hidden": list(a.hidden),
            "activation": a.activation,
            "weights": f"{agent}.npz",
        }
        if agent == "interface":
            _onnx(a, tmp / "interface.onnx")
            m["onnx"] = "interface.onnx"
        agents[agent] = m
    env = _native.Env(task, dict(env_config))
    meta = {
        "format": META_FORMAT,
        "task": task,
        "env_config": env_config,
        "agents": agents,
        "obs_dim": int(env.obs_dim("interface")),
        "action_nvec": [int(n) for n in env.action_space_spec("interface")[1]],
        "network": {
            a: {"hidden": m["hidden"], "activation": m["activation"]}
            for a, m in agents.items()
        },
        "onnx": {"input": "obs", "output": "logits"},
        **(extra or {}),
    }
    (tmp / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    shutil.rmtree(d, ignore_errors=True)
    tmp.rename(d)
    return d


def _onnx(a: ActorExport, path: Path) -> None:
    import warnings

    import torch

    class Logits(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.owner = a.module  # its parameters become the graph's initialisers

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return a.logits(obs)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            Logits().eval(),
            (torch.zeros(1, a.obs_dim),),
            str(path),
            input_names=["obs"],
            output_names=["logits"],
            dynamic_axes={"obs": {0: "N"}, "logits": {0: "N"}},
            dynamo=False,
        )
