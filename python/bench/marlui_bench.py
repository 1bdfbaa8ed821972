"""Agent-steps per second of the marlui environments against the pure-Python peer.

Run: ``.venv/bin/python -m python.bench.marlui_bench`` from the repository root (options:
``--rounds``, ``--seconds``, ``--num-envs``, ``--rust-bin``). Pinned to one CPU; the variants
are measured in interleaved rounds and the medians reported, because the machine is shared and
noisy. ``vector_env`` is measured twice: ``step`` (new output arrays every call) and
``step_into`` (reused buffers from ``VectorEnv.buffers()``); with ``--rust-bin`` the Rust-only
``vec_throughput`` example (reused buffers, no Python) runs in every slice too (a process per
slice; its own timing excludes start-up), as the floor.

Each round alternates the variants in short slices (``SLICES`` per round), so that the load
of the shared machine hits all of them alike. One agent-step is one agent's action applied by
the environment. All three forms are
turn-based (interface turn, then user turn), so a ``parallel_env`` / peer ``step`` call is one
agent-step and a ``vector_env`` call is ``num_envs`` agent-steps. Actions are drawn with numpy
before timing from a pool of valid random actions; finished episodes reset (automatically in
``vector_env``, by the loop in the others), and that reset is inside the timing.
"""

from __future__ import annotations

import argparse
import os

# numpy's OpenBLAS threads would share the pinned CPU with the benchmark; none of the variants
# uses BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import marlui
import numpy as np

from python.bench.pure_python import (
    N_ITEMS,
    N_SLOTS,
    N_TOOL,
    PurePythonCharacterCreation,
)

POOL = 64
SLICES = 10


class VectorRunner:
    """``vector_env`` stepped with pre-drawn valid actions (``num_envs`` agent-steps a call)."""

    def __init__(self, num_envs: int) -> None:
        self.v = marlui.vector_env("character_creation", num_envs=num_envs)
        self.v.reset(seed=0)
        rng = np.random.default_rng(0)
        self.pool = [
            {
                "interface": rng.integers(0, N_ITEMS + 1, (num_envs, N_TOOL)),
                "user": rng.integers(0, N_SLOTS, num_envs),
            }
            for _ in range(8)
        ]
        self.per_call = num_envs
        for a in self.pool:
            self.v.step(a)

    def run(self, seconds: float) -> tuple[int, float]:
        calls = 0
        t0 = time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds:
            for a in self.pool:
                self.v.step(a)
            calls += len(self.pool)
        return calls * self.per_call, elapsed


class BufferRunner(VectorRunner):
    """``vector_env.step_into`` into one set of reused buffers (``VectorEnv.buffers``),
    the same pre-drawn actions as :class:`VectorRunner`."""

    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        self.out = self.v.buffers()

    def run(self, seconds: float) -> tuple[int, float]:
        calls = 0
        v, out = self.v, self.out
        t0 = time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds:
            for a in self.pool:
                v.step_into(a, out)
            calls += len(self.pool)
        return calls * self.per_call, elapsed


def rust_only(binary: str, num_envs: int, seconds: float) -> float:
    """Agent-steps/s of the Rust-only ``vec_throughput`` example (reused buffers), run on
    the pinned CPU."""
    import re
    import subprocess

    text = subprocess.run(
        [binary, str(num_envs), str(seconds)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    m = re.search(r"([0-9.]+) M agent-steps/s", text)
    if m is None:
        raise RuntimeError(f"unexpected vec_throughput output: {text!r}")
    return float(m.group(1)) * 1e6


class LoopRunner:
    """One environment stepped with a pool of valid random actions; an episode that ends
    (termination or truncation) is reset inside the timing."""

    def __init__(self, make: Callable[[], Any]) -> None:
        self.env = make()
        self.env.reset(seed=0)
        rng = np.random.default_rng(0)
        self.pool = [
            {
                "interface": rng.integers(0, N_ITEMS + 1, N_TOOL),
                "user": int(rng.integers(0, N_SLOTS)),
            }
            for _ in range(POOL)
        ]

    def run(self, seconds: float) -> tuple[int, float]:
        env, steps = self.env, 0
        t0 = time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds:
            for a in self.pool:
                _, _, term, trunc, _ = env.step(a)
                if term["user"] or trunc["user"]:
                    env.reset()
            steps += POOL
        return steps, elapsed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=2.0, help="per variant and round")
    ap.add_argument("--num-envs", type=int, nargs="+", default=[256, 4096, 65536])
    ap.add_argument(
        "--rust-bin",
        default=None,
        metavar="PATH",
        help="the built vec_throughput example (target/release/examples/vec_throughput): "
        "run for each --num-envs in every slice of every round, after the Python variants",
    )
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        print(f"pinned to CPU {cpu}")
    print(f"python {platform.python_version()}, numpy {np.__version__}")
    makers: dict[str, Callable[[], Any]] = {
        **{f"vector_env n={n}": (lambda n=n: VectorRunner(n)) for n in args.num_envs},
        **{
            f"vector_env n={n} step_into": (lambda n=n: BufferRunner(n))
            for n in args.num_envs
        },
        "parallel_env": lambda: LoopRunner(
            lambda: marlui.parallel_env("character_creation")
        ),
        "pure Python": lambda: LoopRunner(PurePythonCharacterCreation),
    }
    results: dict[str, list[float]] = {k: [] for k in makers}
    if args.rust_bin:
        results.update({f"Rust vec_throughput n={n}": [] for n in args.num_envs})
    for r in range(args.rounds):
        # Variants alternate in short slices so that load changes hit all of them alike.
        runners = {k: m() for k, m in makers.items()}
        totals = {k: [0, 0.0] for k in makers}
        rust = {n: [0.0, 0.0] for n in args.num_envs} if args.rust_bin else {}
        for _ in range(SLICES):
            for k, runner in runners.items():
                steps, el = runner.run(args.seconds / SLICES)
                totals[k][0] += steps
                totals[k][1] += el
            for n, acc in rust.items():
                # A slice of the same length: rate × time, summed like the others.
                rate = rust_only(str(args.rust_bin), n, args.seconds / SLICES)
                acc[0] += rate * args.seconds / SLICES
                acc[1] += args.seconds / SLICES
        for k, (steps, el) in totals.items():
            results[k].append(steps / el)
        for n, (steps, el) in rust.items():
            results[f"Rust vec_throughput n={n}"].append(steps / el)
        print(
            f"round {r + 1}: "
            + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in results.items())
        )
    pure = results["pure Python"]
    print(
        "\n| form | agent-steps/s (median) | range | × pure Python (median of rounds) |"
    )
    print("|---|---|---|---|")
    for k, v in results.items():
        ratios = [a / b for a, b in zip(v, pure, strict=True)]
        print(
            f"| {k} | {statistics.median(v):,.0f} | {min(v):,.0f}–{max(v):,.0f} "
            f"| {statistics.median(ratios):,.1f}× |"
        )
    # step_into against step and against the Rust floor, per round (same load).
    for n in args.num_envs:
        into = results[f"vector_env n={n} step_into"]
        peers = [f"vector_env n={n}"]
        if args.rust_bin:
            peers.append(f"Rust vec_throughput n={n}")
        for peer in peers:
            r = [a / b for a, b in zip(into, results[peer], strict=True)]
            print(
                f"step_into n={n} / {peer}: median {statistics.median(r):.3f} "
                f"(rounds {', '.join(f'{x:.3f}' for x in r)})"
            )


if __name__ == "__main__":
    main()
