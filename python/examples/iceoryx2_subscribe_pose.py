"""Prints the Omni tool pose the `haptics` host publishes on `haptics/omni/pose`.

    python python/examples/iceoryx2_subscribe_pose.py            # until Ctrl-C
    python python/examples/iceoryx2_subscribe_pose.py --json --count 10 --root haptics

Needs the `iceoryx2` package (0.10, the version of the host's Rust crate). One line per pose:
sequence number, tracking state, position (m, device frame), moment axis, velocity (m/s) and
the latency from the pose's time stamp to its receipt here (both `CLOCK_MONOTONIC`). Gaps in
`seq` (poses overwritten because this process fell behind) are counted and reported on exit.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import iceoryx2 as iox2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from iceoryx2_haptics import (
    DEFAULT_ROOT,
    TRACK_STATES,
    OmniPoseSample,
    make_node,
    monotonic_ns,
    open_topic,
)


def describe(pose: OmniPoseSample, now_ns: int) -> str:
    """One human-readable line."""

    def vec(v: object) -> str:
        return "[" + ", ".join(f"{x:+.6f}" for x in v) + "]"  # type: ignore[attr-defined]

    latency_us = (now_ns - pose.t_ns) / 1e3
    return (
        f"seq={pose.seq} {TRACK_STATES.get(pose.state, '?')} p={vec(pose.position)}m "
        f"axis={vec(pose.axis)} v={vec(pose.velocity)}m/s latency={latency_us:.1f}us"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=DEFAULT_ROOT, help="topic root")
    parser.add_argument("--count", type=int, help="exit after this many poses")
    parser.add_argument("--timeout", type=float, help="exit after this many seconds")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)

    node = make_node()
    service = open_topic(node, "omni/pose", args.root)
    subscriber = service.subscriber_builder().create()
    print(f"subscribed to {args.root}/omni/pose", file=sys.stderr, flush=True)

    received = missed = 0
    last_seq: int | None = None
    start = time.monotonic()
    cycle = iox2.Duration.from_millis(1)
    try:
        while args.count is None or received < args.count:
            if args.timeout is not None and time.monotonic() - start > args.timeout:
                break
            node.wait(cycle)
            while args.count is None or received < args.count:
                sample = subscriber.receive()
                if sample is None:
                    break
                # Copy out of shared memory before the sample is released.
                pose = OmniPoseSample.from_buffer_copy(sample.payload().contents)
                now = monotonic_ns()
                if last_seq is not None and pose.seq > last_seq + 1:
                    missed += pose.seq - last_seq - 1
                last_seq = pose.seq
                received += 1
                if args.json:
                    print(json.dumps(pose.to_dict()), flush=True)
                else:
                    print(describe(pose, now), flush=True)
    except iox2.NodeWaitFailure:
        pass  # Ctrl-C or SIGTERM
    print(f"{received} poses, {missed} missed", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
