"""Publish → receive latency of the haptics pose topic into a *Python* subscriber.

    cargo build --release -p host --bin ipc-bench
    .venv/bin/python python/tools/ipc_latency_py.py --seconds 10 --mode busy
    .venv/bin/python python/tools/ipc_latency_py.py --seconds 10 --mode wait

Starts `ipc-bench --source` (the host's publisher, 1 kHz `OmniPoseSample`s on
`ROOT/omni/pose`, each stamped with `CLOCK_MONOTONIC` just before the publish) and subscribes
with the `iceoryx2` PyPI package through `python/examples/iceoryx2_haptics.py`, the way a
Python application would. Receiver modes: `busy` polls `receive()` in a loop (one core at
100 %), `wait` sleeps in `node.wait(--wait-us)` between polls. Prints one JSON object:
received / missed, latency p50 / p99 / p99.9 / max in µs (receipt includes copying the sample
out of shared memory), and the source's own counters.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT_DIR = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT_DIR / "python" / "examples"))

import iceoryx2 as iox2
from iceoryx2_haptics import (
    OmniPoseSample,
    make_node,
    monotonic_ns,
    open_topic,
)


def percentiles_us(ns: list[int]) -> dict[str, float | int | None]:
    """p50 / p99 / p99.9 / max of `ns` in µs.

    The workspace's one percentile definition (`mpcc::metrics::percentile`, NumPy's default):
    linear interpolation between the closest ranks, rank = p·(n − 1) on the sorted values.
    """
    s = sorted(ns)
    if not s:
        return {"n": 0, "p50": None, "p99": None, "p99_9": None, "max": None}

    def q(p: float) -> float:
        rank = p * (len(s) - 1)
        lo, hi = math.floor(rank), math.ceil(rank)
        return (s[lo] + (rank - lo) * (s[hi] - s[lo])) / 1e3

    return {
        "n": len(s),
        "p50": q(0.5),
        "p99": q(0.99),
        "p99_9": q(0.999),
        "max": s[-1] / 1e3,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--mode", choices=["busy", "wait"], default="busy")
    parser.add_argument(
        "--wait-us", type=int, default=100, help="poll period of `wait`"
    )
    parser.add_argument(
        "--bench",
        type=Path,
        default=ROOT_DIR / "target" / "release" / "ipc-bench",
        help="the ipc-bench binary",
    )
    args = parser.parse_args(argv)
    if not args.seconds > 0 or args.wait_us <= 0:
        parser.error("--seconds and --wait-us must be > 0")
    if not args.bench.is_file():
        parser.error(
            f"{args.bench} not found: cargo build --release -p host --bin ipc-bench"
        )

    root = f"pylat-{os.getpid()}/haptics"
    node = make_node()
    subscriber = open_topic(node, "omni/pose", root).subscriber_builder().create()
    source = subprocess.Popen(
        [str(args.bench), "--source", "--root", root, "--seconds", str(args.seconds)],
        stdout=subprocess.PIPE,
        text=True,
    )
    latencies: list[int] = []
    missed = 0
    last_seq: int | None = None
    cycle = iox2.Duration.from_micros(args.wait_us)
    deadline = time.monotonic() + args.seconds + 10.0
    while source.poll() is None and time.monotonic() < deadline:
        if args.mode == "wait":
            node.wait(cycle)
        while (sample := subscriber.receive()) is not None:
            pose = OmniPoseSample.from_buffer_copy(sample.payload().contents)
            latencies.append(monotonic_ns() - pose.t_ns)
            if last_seq is not None and pose.seq > last_seq + 1:
                missed += pose.seq - last_seq - 1
            last_seq = pose.seq
    if source.poll() is None:
        source.kill()
        print("ipc_latency_py: the source did not end", file=sys.stderr)
        return 2
    out, _ = source.communicate()
    print(
        json.dumps(
            {
                "mode": args.mode,
                "seconds": args.seconds,
                "received": len(latencies),
                "missed": missed,
                "latency_us": percentiles_us(latencies),
                "source": json.loads(out) if out.strip() else None,
                "loadavg": os.getloadavg()[0],
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
