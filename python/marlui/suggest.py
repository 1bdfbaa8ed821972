"""Ask a trained interface policy for the UI adaptation of a state (numpy only, no Ray).

``marlui suggest RUN_DIR --state JSON`` prints one JSON line; without ``--state`` it reads one
state per line from stdin and answers each on its own line (a UI can keep the process open).
A state is the interface agent's observation: ``{"obs": [...]}`` (``obs_dim`` floats in
[0, 1], the layout of ``crates/marlui-env/README.md``), a bare list of floats, or a list of
such lists / ``{"obs": [[...], ...]}`` for a batch. The answer:
``{"action": [...], "slots": [{"slot": 0, "element": 4, "label": "shirt: red"}, ...]}``
(character creation: per toolbar slot ``0`` keeps the static page's item, ``i + 1`` shows
item ``i``; other tasks: the action with its meaning in ``crates/marlui-env/README.md``), a
list of those for a batch, or ``{"error": "..."}`` for a bad line on stdin.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from marlui.policy import MlpPolicy, PolicyLoadError, load_interface_policy


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``marlui suggest`` options."""
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a `marlui train` run")
    p.add_argument(
        "--state",
        default=None,
        metavar="JSON",
        help="the state (default: one JSON state per stdin line)",
    )


class StateError(ValueError):
    """A state that is not an interface observation of the policy's size."""


def parse_state(text: str, obs_dim: int) -> tuple[np.ndarray, bool]:
    """``(obs (N, obs_dim) float32, batched)`` from a JSON state."""
    try:
        v: Any = json.loads(text)
    except json.JSONDecodeError as e:
        raise StateError(f"state is not JSON: {e}") from None
    if isinstance(v, dict):
        if "obs" not in v:
            raise StateError('state must be {"obs": [...]} or a list of floats')
        v = v["obs"]
    try:
        x = np.asarray(v, dtype=np.float32)
    except (TypeError, ValueError):
        raise StateError(
            "obs must be a list of numbers (or a list of such lists)"
        ) from None
    batched = x.ndim == 2
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != obs_dim:
        raise StateError(
            f"obs must have {obs_dim} values (or be a batch of rows of {obs_dim}), "
            f"got shape {list(np.shape(v))}"
        )
    if not np.isfinite(x).all():
        raise StateError("obs holds NaN or infinite values")
    return x, batched


class Suggester:
    """A trained interface policy with the labels of its task's elements."""

    def __init__(self, run_dir: Path) -> None:
        self.policy: MlpPolicy = load_interface_policy(run_dir)
        meta = self.policy.meta
        self.task = str(meta.get("task", ""))
        self.labels: list[str] | None = None
        try:
            from marlui import _native

            env = _native.Env(self.task, dict(meta.get("env_config", {})))
            self.labels = [env.element_label(i) for i in range(env.n_elements)]
        except (ImportError, ValueError):
            self.labels = None

    def answer(self, text: str) -> Any:
        x, batched = parse_state(text, self.policy.obs_dim)
        acts = self.policy.act(x)
        rows = [self._describe(np.atleast_1d(a)) for a in acts]
        return rows if batched else rows[0]

    def _describe(self, a: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {"action": [int(v) for v in a]}
        if self.task == "character_creation":
            slots = []
            for s, v in enumerate(a):
                el = int(v) - 1 if v > 0 else None
                label = (
                    "static page item"
                    if el is None
                    else (
                        self.labels[el]
                        if self.labels and el < len(self.labels)
                        else None
                    )
                )
                slots.append({"slot": s, "element": el, "label": label})
            out["slots"] = slots
        return out


def run(args: argparse.Namespace) -> int:
    """``marlui suggest``."""
    try:
        sug = Suggester(args.run_dir)
    except PolicyLoadError as e:
        print(f"marlui suggest: error: {e}", file=sys.stderr)
        return 1
    if args.state is not None:
        try:
            print(json.dumps(sug.answer(args.state)))
        except StateError as e:
            print(f"marlui suggest: error: {e}", file=sys.stderr)
            return 1
        return 0
    status = 0
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            print(json.dumps(sug.answer(line)), flush=True)
        except StateError as e:
            print(json.dumps({"error": str(e)}), flush=True)
            status = 1
    return status
