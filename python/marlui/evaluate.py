"""Evaluate a trained run against the thesis's baselines, by initial attribute difference (IAD).

``marlui evaluate RUN_DIR [--episodes N]`` plays ``N`` episodes per IAD (``1..n_attr``) for
every pair of

* an interface: ``trained`` (the run's interface agent), ``static`` (the task's fixed layout),
  ``random`` (a uniformly random adaptation every turn), ``oracle`` (reads the goal: what no
  goal-agnostic interface can beat) and ``svm`` (``marlui.svm``: an RBF SVM trained on
  interactions with the static interface, its top-3 items in the slots);
* a user: ``trained`` (the run's user agent) or ``scripted`` (the environment's scripted user:
  needed items first, else "Next").

Policies act deterministically (argmax). Episodes at one IAD start from the same goals and
inputs for every pair (common seeds), so differences are the methods'. Each figure is the mean
over the episodes (± SD): success rate, user actions per episode (all episodes; a failed one
counts its click limit) and the user model's task time (s). A run trained on a share of the
goals (``--env goal_fraction=…``) is evaluated on those goals (``seen``) and on the others
(``unseen``): the thesis's generalisation test.

Writes ``OUT/evaluation.json`` (settings, the SVM's data and accuracy, timings, one row per
user × interface × goals × IAD), ``OUT/evaluation.md`` (the tables) and, with matplotlib,
``OUT/actions_by_iad.png``, ``OUT/training.png`` (from ``progress.jsonl``) and
``OUT/generalisation.png`` (runs trained on a share of the goals). ``OUT`` defaults to
``RUN_DIR/evaluation``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from marlui.cli import CliError, env_settings, strict_json

INTERFACES = ("trained", "static", "random", "oracle", "svm")
USERS = ("trained", "scripted")
#: settings of training that do not apply to an evaluation at fixed IADs
_DROPPED = ("iad", "iad_mean")

# An actor: (vector env, the acting agent's observations, rows still playing) -> actions.
Actor = Callable[[Any, np.ndarray, np.ndarray], np.ndarray]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``marlui evaluate`` options."""
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a `marlui train` run")
    p.add_argument(
        "--episodes",
        type=int,
        default=1000,
        metavar="N",
        help="episodes per IAD, interface and user (default 1000)",
    )
    p.add_argument(
        "--interfaces",
        default=",".join(INTERFACES),
        help=f"comma-separated subset of {','.join(INTERFACES)}",
    )
    p.add_argument(
        "--users",
        default=None,
        help=f"subset of {','.join(USERS)} (default: both, or scripted for a run "
        "without a trained user)",
    )
    p.add_argument(
        "--iad", default=None, metavar="1,2,…", help="IADs (default 1..n_attr)"
    )
    p.add_argument(
        "--seed", type=int, default=2024, help="episode seeds (default 2024)"
    )
    p.add_argument(
        "--svm-samples",
        type=int,
        default=3000,
        metavar="N",
        help="simulated selections on the static interface to train the SVM on",
    )
    p.add_argument(
        "--svm-log",
        action="append",
        default=[],
        type=Path,
        metavar="FILE.jsonl",
        help="train the SVM on `marlui serve` logs (people) instead; repeatable",
    )
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="environment setting for the evaluation (over the run's), repeatable",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output directory (RUN_DIR/evaluation)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _choices(s: str, allowed: tuple[str, ...], what: str) -> list[str]:
    out = [x.strip() for x in s.split(",") if x.strip()]
    bad = [x for x in out if x not in allowed]
    if bad or not out:
        raise CliError(
            f"--{what}: expected a comma-separated subset of {','.join(allowed)}, got {s!r}"
        )
    return list(dict.fromkeys(out))


# --------------------------------------------------------------------------------------
# Actors


def policy_actor(policy: Any) -> Actor:
    """A trained policy (``marlui.policy.MlpPolicy``) on the rows still playing; the rows
    that have finished get action 0 (ignored: they only wait for the others)."""

    def act(venv: Any, obs: np.ndarray, playing: np.ndarray) -> np.ndarray:
        a = policy.act(obs[playing])
        out = np.zeros((obs.shape[0], *a.shape[1:]), dtype=a.dtype)
        out[playing] = a
        return out

    return act


def reference_actor(interface: str, agent: str) -> Actor:
    """``agent``'s reference action: ``interface`` (static, random, oracle) for the interface,
    the scripted user and motor level otherwise (batched in Rust)."""

    def act(venv: Any, obs: np.ndarray, playing: np.ndarray) -> np.ndarray:
        return venv.reference_actions(interface)[agent]

    return act


def play(
    task: str,
    env_config: dict[str, Any],
    iad: int,
    episodes: int,
    seed: int,
    actors: dict[str, Actor],
) -> dict[str, np.ndarray]:
    """One episode in each of ``episodes`` environments at ``iad`` initial differences, every
    agent played by its actor; returns ``success``, ``actions`` and ``task_time`` per
    episode."""
    import marlui

    venv = marlui.vector_env(task, episodes, **env_config, iad=iad)
    obs, _ = venv.reset(seed=seed)
    done = np.zeros(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    actions = np.zeros(episodes, dtype=np.float64)
    task_time = np.zeros(episodes, dtype=np.float64)
    # Every turn is one agent's; an episode has at most max_steps user actions.
    env = marlui._native.Env(task, {**env_config, "iad": iad})
    limit = (int(env.max_steps) + 1) * len(venv.agents) + 1
    for _ in range(limit):
        if done.all():
            break
        agent = venv.turn
        a = actors[agent](venv, obs[agent], ~done)
        obs, _, term, trunc, info = venv.step({agent: a})
        end = (term["user"] | trunc["user"]) & ~done
        success[end] = info["success"][end]
        actions[end] = info["n_actions"][end]
        task_time[end] = info["task_time"][end]
        done |= end
    if not done.all():  # the environment's time limit makes this unreachable
        raise RuntimeError(
            f"{int((~done).sum())} episodes did not end in {limit} turns"
        )
    return {"success": success, "actions": actions, "task_time": task_time}


def summarise(r: dict[str, np.ndarray]) -> dict[str, float]:
    """Means and SDs of one cell (SD with ``n - 1``; 0 for one episode)."""
    n = r["actions"].size
    ddof = 1 if n > 1 else 0
    ok = r["success"]
    return {
        "episodes": int(n),
        "success_rate": float(ok.mean()),
        "actions": float(r["actions"].mean()),
        "actions_sd": float(r["actions"].std(ddof=ddof)),
        "actions_success": float(r["actions"][ok].mean()) if ok.any() else math.nan,
        "task_time": float(r["task_time"].mean()),
        "task_time_sd": float(r["task_time"].std(ddof=ddof)),
    }


# --------------------------------------------------------------------------------------
# The evaluation


def _user_slot_fn(policy: Any) -> Callable[[Any, np.ndarray], int]:
    return lambda env, obs: int(policy.act(np.asarray(obs, np.float32)))


def evaluate(
    run_dir: Path,
    episodes: int,
    interfaces: list[str],
    users: list[str] | None,
    iads: list[int] | None,
    seed: int,
    svm_samples: int,
    svm_logs: list[Path],
    env_over: dict[str, Any],
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """The whole evaluation as a JSON-ready dict (see the module doc)."""
    from marlui import _native
    from marlui.policy import load_policy, read_meta

    export_dir, meta = read_meta(run_dir)
    task = str(meta["task"])
    base = {k: v for k, v in meta.get("env_config", {}).items() if k not in _DROPPED}
    base.update(env_over)
    pols = {a: load_policy(export_dir, a) for a in meta["agents"]}
    if users is None:
        users = ["trained", "scripted"] if "user" in pols else ["scripted"]
    for role, chosen, agent in (
        ("interfaces", interfaces, "interface"),
        ("users", users, "user"),
    ):
        if "trained" in chosen and agent not in pols:
            raise CliError(
                f"{run_dir} has no trained {agent} (only {', '.join(sorted(pols))}); "
                f"leave 'trained' out of --{role}"
            )
    probe = _native.Env(task, dict(base))
    n_attr = int(probe.n_attributes)
    iads = iads or list(range(1, n_attr + 1))
    if any(not 1 <= k <= n_attr for k in iads):
        raise CliError(f"--iad: values must be in 1..{n_attr}, got {iads}")
    agents = list(probe.agents)
    goal_sets = {"all": base}
    if float(base.get("goal_fraction", 1.0)) < 1.0 and not base.get("goal_holdout"):
        goal_sets = {"seen": base, "unseen": {**base, "goal_holdout": True}}

    svms: dict[str, Any] = {}
    svm_info: dict[str, Any] = {}
    t_svm = time.perf_counter()
    if "svm" in interfaces:
        from marlui import svm as svm_mod

        for user in users:
            key = "people" if svm_logs else user
            if key not in svms:
                user_fn = None if user == "scripted" else _user_slot_fn(pols["user"])
                svms[key] = svm_mod.from_sources(
                    base, svm_logs, user_fn, svm_samples, seed
                )
                svm_info[key] = svms[key].info
                log(
                    f"svm ({key}): {svms[key].info['samples']} selections, top-3 accuracy "
                    f"{svms[key].info['test_top3_accuracy']:.3f} on held-out data, "
                    f"{svms[key].info['params']}, {svms[key].info['fit_s']:.1f} s"
                )
    t_svm = time.perf_counter() - t_svm

    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    n_episodes = 0
    for goals, cfg in goal_sets.items():
        for user in users:
            for iface in interfaces:
                actors: dict[str, Actor] = {}
                for agent in agents:
                    if agent == "interface":
                        if iface == "trained":
                            actors[agent] = policy_actor(pols["interface"])
                        elif iface == "svm":
                            # the SVM's act(obs) has a policy's shape contract
                            actors[agent] = policy_actor(
                                svms["people" if svm_logs else user]
                            )
                        else:
                            actors[agent] = reference_actor(iface, agent)
                    elif user == "trained" and agent in pols:
                        actors[agent] = policy_actor(pols[agent])
                    else:
                        actors[agent] = reference_actor("static", agent)
                for iad in iads:
                    r = play(task, cfg, iad, episodes, seed + iad, actors)
                    n_episodes += episodes
                    rows.append(
                        {
                            "goals": goals,
                            "user": user,
                            "interface": iface,
                            "iad": iad,
                            **summarise(r),
                        }
                    )
            log(f"{goals} goals, {user} user: done ({time.perf_counter() - t0:.1f} s)")
    t_play = time.perf_counter() - t0
    return {
        "format": 1,
        "run_dir": str(run_dir),
        "task": task,
        "env_config": base,
        "episodes_per_cell": episodes,
        "seed": seed,
        "iads": iads,
        "svm": svm_info,
        "timing": {
            "episodes": n_episodes,
            "play_s": t_play,
            "svm_fit_s": t_svm,
            "episodes_per_s": n_episodes / t_play if t_play > 0 else math.nan,
        },
        "rows": rows,
    }


# --------------------------------------------------------------------------------------
# Tables


def markdown(result: dict[str, Any]) -> str:
    """The thesis-style tables: methods × IAD, actions (mean ± SD) and success; task time."""
    rows = result["rows"]
    iads = result["iads"]
    timing = result["timing"]
    summary = (
        f"Task `{result['task']}`, {result['episodes_per_cell']} episodes per IAD and "
        f"method, seed {result['seed']}; {timing['episodes']:,} episodes in "
        f"{timing['play_s']:.1f} s (SVM fit {timing['svm_fit_s']:.1f} s)."
    )
    out = [f"# Evaluation of `{result['run_dir']}`", "", summary, ""]
    for name, info in result["svm"].items():
        out.append(
            f"SVM ({name}): {info['samples']} selections on the static interface, "
            f"C = {info['params']['C']:g}, gamma = {info['params']['gamma']:g}, "
            f"top-3 accuracy {100 * info['test_top3_accuracy']:.1f} % on held-out data."
        )
    if result["svm"]:
        out.append("")
    groups = dict.fromkeys((r["goals"], r["user"]) for r in rows)
    for goals, user in groups:
        sel = [r for r in rows if r["goals"] == goals and r["user"] == user]
        title = f"## {user.capitalize()} user"
        if goals != "all":
            title += f", {goals} goals"
        out += [title, "", "Actions per episode (mean ± SD; success rate)", ""]
        head = "| interface | " + " | ".join(f"IAD {k}" for k in iads) + " | mean |"
        out += [head, "|---" * (len(iads) + 2) + "|"]
        for iface in dict.fromkeys(r["interface"] for r in sel):
            cells = [r for r in sel if r["interface"] == iface]
            by = {r["iad"]: r for r in cells}
            txt = [
                f"{by[k]['actions']:.2f} ± {by[k]['actions_sd']:.2f} "
                f"({100 * by[k]['success_rate']:.1f} %)"
                for k in iads
            ]
            mean = np.mean([by[k]["actions"] for k in iads])
            out.append(f"| {iface} | " + " | ".join(txt) + f" | {mean:.2f} |")
        out += [
            "",
            "Task time (s, mean ± SD)",
            "",
            head,
            "|---" * (len(iads) + 2) + "|",
        ]
        for iface in dict.fromkeys(r["interface"] for r in sel):
            by = {r["iad"]: r for r in sel if r["interface"] == iface}
            txt = [
                f"{by[k]['task_time']:.2f} ± {by[k]['task_time_sd']:.2f}" for k in iads
            ]
            mean = np.mean([by[k]["task_time"] for k in iads])
            out.append(f"| {iface} | " + " | ".join(txt) + f" | {mean:.2f} |")
        out.append("")
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    """``marlui evaluate``."""
    if args.episodes < 1:
        raise CliError(f"--episodes must be at least 1, got {args.episodes}")
    if args.svm_samples < 30:
        raise CliError(f"--svm-samples must be at least 30, got {args.svm_samples}")
    interfaces = _choices(args.interfaces, INTERFACES, "interfaces")
    users = _choices(args.users, USERS, "users") if args.users is not None else None
    iads = None
    if args.iad is not None:
        try:
            iads = sorted({int(x) for x in args.iad.split(",") if x.strip()})
        except ValueError:
            raise CliError(
                f"--iad: expected integers like 1,2,3, got {args.iad!r}"
            ) from None
        if not iads:
            raise CliError("--iad: no values")
    env_over = env_settings(args.env)
    from marlui.policy import PolicyLoadError

    try:
        result = evaluate(
            args.run_dir,
            args.episodes,
            interfaces,
            users,
            iads,
            args.seed,
            args.svm_samples,
            list(args.svm_log),
            env_over,
        )
    except PolicyLoadError as e:
        raise CliError(str(e)) from None
    out: Path = args.out or args.run_dir / "evaluation"
    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(
        json.dumps(strict_json(result), indent=1) + "\n"
    )
    md = markdown(result)
    (out / "evaluation.md").write_text(md)
    print(md)
    if not args.no_plots:
        from marlui import plots

        for png in plots.evaluation_plots(result, args.run_dir, out):
            print(f"wrote {png}")
    return 0
