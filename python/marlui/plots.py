"""PNG plots of a run and its evaluation (matplotlib, headless; in the train extra).

* :func:`training_curves` — ``progress.jsonl``: success rate, actions per episode and the
  curriculum mean over wall time;
* :func:`actions_by_iad` — ``marlui evaluate`` rows: actions per episode by IAD, one line per
  interface, one panel per user (95 % confidence intervals of the mean);
* :func:`generalisation` — a run trained on a share of the goals: its interface on the goals
  it saw and on the unseen ones, with the static interface for reference.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

STYLE = {
    "trained": ("#1f77b4", "o"),
    "static": ("#7f7f7f", "s"),
    "random": ("#d62728", "x"),
    "oracle": ("#2ca02c", "^"),
    "svm": ("#ff7f0e", "D"),
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_progress(path: Path) -> list[dict[str, Any]]:
    """The iterations of ``progress.jsonl`` (lines that are not JSON objects are skipped:
    a run killed mid-write leaves a partial last line)."""
    rows = []
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict) and "iteration" in r:
            rows.append(r)
    return rows


def training_curves(progress: Sequence[dict[str, Any]], png: Path) -> Path:
    """Success rate, actions per episode and curriculum mean over wall minutes."""
    plt = _pyplot()
    t = [r.get("wall_s", 0.0) / 60 for r in progress]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4), constrained_layout=True)
    panels = [
        ("success_rate", "success rate (iteration)"),
        ("actions_per_episode", "user actions per episode"),
        ("curriculum_mean", "curriculum: mean IAD"),
    ]
    for a, (key, label) in zip(ax, panels, strict=True):
        y = [r.get(key) for r in progress]
        a.plot(t, [math.nan if v is None else v for v in y], lw=1.2)
        a.set_xlabel("wall time (min)")
        a.set_title(label, fontsize=10)
        a.grid(alpha=0.3)
    ax[0].set_ylim(0, 1.02)
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


def _ci(r: dict[str, Any]) -> float:
    n = max(int(r["episodes"]), 1)
    return 1.96 * float(r["actions_sd"]) / math.sqrt(n)


def actions_by_iad(rows: Sequence[dict[str, Any]], png: Path, goals: str) -> Path:
    """Actions per episode by IAD for every interface, one panel per user."""
    plt = _pyplot()
    sel = [r for r in rows if r["goals"] == goals]
    users = list(dict.fromkeys(r["user"] for r in sel))
    fig, ax = plt.subplots(
        1, len(users), figsize=(5.2 * len(users), 3.8), squeeze=False, sharey=True
    )
    for a, user in zip(ax[0], users, strict=True):
        for iface in dict.fromkeys(r["interface"] for r in sel):
            cells = sorted(
                (r for r in sel if r["user"] == user and r["interface"] == iface),
                key=lambda r: r["iad"],
            )
            color, marker = STYLE.get(iface, (None, "o"))
            a.errorbar(
                [r["iad"] for r in cells],
                [r["actions"] for r in cells],
                yerr=[_ci(r) for r in cells],
                label=iface,
                color=color,
                marker=marker,
                capsize=3,
                lw=1.2,
            )
        a.set_title(f"{user} user", fontsize=10)
        a.set_xlabel("initial attribute differences (IAD)")
        a.set_xticks(sorted({r["iad"] for r in sel}))
        a.grid(alpha=0.3)
    ax[0][0].set_ylabel("user actions per episode")
    ax[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


def generalisation(rows: Sequence[dict[str, Any]], png: Path, fraction: float) -> Path:
    """The trained interface (and the static one) on seen and unseen goals, by IAD."""
    plt = _pyplot()
    users = list(dict.fromkeys(r["user"] for r in rows))
    fig, ax = plt.subplots(
        2, len(users), figsize=(5.2 * len(users), 6.4), squeeze=False, sharex=True
    )
    for j, user in enumerate(users):
        for iface in ("trained", "static"):
            for goals, ls in (("seen", "-"), ("unseen", "--")):
                cells = sorted(
                    (
                        r
                        for r in rows
                        if r["user"] == user
                        and r["interface"] == iface
                        and r["goals"] == goals
                    ),
                    key=lambda r: r["iad"],
                )
                if not cells:
                    continue
                color, marker = STYLE[iface]
                x = [r["iad"] for r in cells]
                lab = f"{iface}, {goals} goals"
                ax[0][j].plot(
                    x,
                    [r["actions"] for r in cells],
                    ls,
                    color=color,
                    marker=marker,
                    label=lab,
                )
                ax[1][j].plot(
                    x,
                    [r["success_rate"] for r in cells],
                    ls,
                    color=color,
                    marker=marker,
                    label=lab,
                )
        ax[0][j].set_title(
            f"{user} user; trained on {100 * fraction:.0f} % of the goals", fontsize=10
        )
        ax[1][j].set_xlabel("initial attribute differences (IAD)")
        ax[1][j].set_xticks(sorted({r["iad"] for r in rows}))
        ax[1][j].set_ylim(0, 1.02)
        for a in ax[:, j]:
            a.grid(alpha=0.3)
    ax[0][0].set_ylabel("user actions per episode")
    ax[1][0].set_ylabel("success rate")
    ax[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


def evaluation_plots(result: dict[str, Any], run_dir: Path, out: Path) -> list[Path]:
    """Every plot that the evaluation (and the run's progress log) supports."""
    written = []
    progress = run_dir / "progress.jsonl"
    if progress.is_file():
        rows = read_progress(progress)
        if rows:
            written.append(training_curves(rows, out / "training.png"))
    goals = list(dict.fromkeys(r["goals"] for r in result["rows"]))
    main = "all" if "all" in goals else "seen"
    written.append(actions_by_iad(result["rows"], out / "actions_by_iad.png", main))
    if "unseen" in goals:
        frac = float(result["env_config"].get("goal_fraction", 1.0))
        written.append(generalisation(result["rows"], out / "generalisation.png", frac))
    return written
