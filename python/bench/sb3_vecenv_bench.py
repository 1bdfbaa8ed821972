"""Environment steps per second of Stable-Baselines3 over the MARLUI single-agent views:
``marlui.sb3_vecenv.BatchedVecEnv`` against ``DummyVecEnv`` of ``Monitor``-wrapped
``interface_env`` / ``user_env`` (what ``marlui sb3 --vec batched|dummy`` builds).

Run from the repository root: ``.venv/bin/python -m python.bench.sb3_vecenv_bench``
(options ``--rounds``, ``--num-envs``, ``--agent``, ``--steps``, ``--rollouts``,
``--learn-steps``). Pinned
to one CPU, torch at one thread (after one untimed warm-up ``learn``); the two vectorisations
alternate within each round, in alternating order, and the medians over rounds are reported. Two figures per vectorisation:

* ``env``: ``step_async`` + ``step_wait`` with actions drawn from the action space before
  timing (the environments' own cost as SB3 sees it, infos and auto-reset included);
* ``collect``: PPO's ``collect_rollouts`` for ``--rollouts`` rollouts of 256 steps per
  environment (the policy's forward pass, the environments, the rollout buffer; no update);
* ``learn``: ``PPO("MlpPolicy").learn`` for ``--learn-steps`` environment steps (rollout
  collection with the policy's forward pass, plus the updates) with ``marlui sb3``'s
  defaults except a small network (64, 64) and ``n_epochs`` 4, steps per second of wall time.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import platform
import statistics
import time
from typing import Any

import numpy as np
from marlui.sb3 import DEFAULTS, make_env


def _cfg(agent: str, vec: str) -> dict[str, Any]:
    cfg = {**DEFAULTS, "agent": agent, "vec": vec, "env_config": {}}
    cfg["interface_policy"] = "static" if agent == "user" else None
    return cfg


def env_rate(agent: str, vec: str, n: int, steps: int) -> float:
    """Environment steps per second (``n`` per ``step_wait``)."""
    venv = make_env(_cfg(agent, vec), n, 0)
    venv.reset()
    space = venv.action_space
    space.seed(0)
    pool = [np.stack([space.sample() for _ in range(n)]) for _ in range(16)]
    calls = max(1, steps // n)
    t0 = time.perf_counter()
    for k in range(calls):
        venv.step_async(pool[k % len(pool)])
        venv.step_wait()
    el = time.perf_counter() - t0
    venv.close()
    return calls * n / el


def _model(agent: str, vec: str, n: int) -> Any:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    cfg = _cfg(agent, vec)
    return PPO(
        "MlpPolicy",
        make_env(cfg, n, 0),
        n_steps=int(cfg["n_steps"]),
        batch_size=int(cfg["batch_size"]),
        n_epochs=4,
        gamma=float(cfg["gamma"]),
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
        verbose=0,
    )


def collect_rate(agent: str, vec: str, n: int, rollouts: int) -> float:
    """PPO's rollout collection (``collect_rollouts``: the policy's forward pass, the
    environments, the rollout buffer) in environment steps per second, no updates."""
    model = _model(agent, vec, n)
    _, callback = model._setup_learn(total_timesteps=10**9, callback=None)
    callback.on_training_start(locals(), globals())
    t0 = time.perf_counter()
    for _ in range(rollouts):
        model.collect_rollouts(
            model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps
        )
    el = time.perf_counter() - t0
    model.env.close()
    return rollouts * model.n_steps * n / el


def learn_rate(agent: str, vec: str, n: int, steps: int) -> float:
    """``model.learn`` environment steps per second of wall time."""
    model = _model(agent, vec, n)
    venv = model.env
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    el = time.perf_counter() - t0
    done = int(model.num_timesteps)
    venv.close()
    return done / el


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--num-envs", type=int, nargs="+", default=[8, 64])
    ap.add_argument("--agent", choices=("interface", "user"), default="interface")
    ap.add_argument("--steps", type=int, default=200_000, help="env figure: steps")
    ap.add_argument(
        "--rollouts",
        type=int,
        default=2,
        help="collect figure: rollouts (of 256 steps)",
    )
    ap.add_argument(
        "--learn-steps", type=int, default=16_384, help="learn figure: steps (0 = skip)"
    )
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        print(f"pinned to CPU {cpu}")
    import stable_baselines3
    import torch

    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"stable-baselines3 {stable_baselines3.__version__}, torch {torch.__version__}, "
        f"agent {args.agent}"
    )
    # torch's first-call costs outside the timing
    learn_rate(args.agent, "dummy", 2, 512)
    results: dict[str, list[float]] = {}
    for r in range(args.rounds):
        line = []
        # The order alternates between rounds, so that neither always runs first.
        vecs = ("batched", "dummy") if r % 2 == 0 else ("dummy", "batched")
        for n in args.num_envs:
            for vec in vecs:
                k = f"env n={n} {vec}"
                results.setdefault(k, []).append(
                    env_rate(args.agent, vec, n, args.steps)
                )
                line.append(f"{k} {results[k][-1]:,.0f}")
            for vec in vecs:
                k = f"collect n={n} {vec}"
                rate = collect_rate(args.agent, vec, n, args.rollouts)
                results.setdefault(k, []).append(rate)
                line.append(f"{k} {rate:,.0f}")
            if args.learn_steps:
                for vec in vecs:
                    k = f"learn n={n} {vec}"
                    rate = learn_rate(args.agent, vec, n, args.learn_steps)
                    results.setdefault(k, []).append(rate)
                    line.append(f"{k} {rate:,.0f}")
        print(f"round {r + 1}: " + ", ".join(line), flush=True)
    print(
        "\n| figure | env steps/s (median) | range | batched / dummy (median per round) |"
    )
    print("|---|---|---|---|")
    for k, v in results.items():
        ratio = ""
        if k.endswith(" batched"):
            d = results[k.removesuffix(" batched") + " dummy"]
            ratio = (
                f"{statistics.median(a / b for a, b in zip(v, d, strict=True)):.2f}×"
            )
        print(
            f"| {k} | {statistics.median(v):,.0f} | {min(v):,.0f}–{max(v):,.0f} | {ratio} |"
        )


if __name__ == "__main__":
    main()
