"""Sends force intents to the `haptics` host on `haptics/omni/intent`.

    # a constant force of 0.1 N along +z for 5 s
    python python/examples/iceoryx2_send_intent.py --force 0 0 0.1 --seconds 5
    # a spring pulling the tool to (0, 0, 0.03) m with 20 N/m, capped at 0.3 N
    python python/examples/iceoryx2_send_intent.py --spring 0 0 0.03 --stiffness 20

Needs the `iceoryx2` package (0.10). Forces are newtons in the Omni device frame (origin at
the electromagnet centre, z up). The host applies the newest intent until it is
`--timeout-ms` old (0: its default, 100 ms), so a sender that stops (or dies) leaves the
tool force-free. The spring reads the tool position from `haptics/omni/pose`; while no
pose is tracked it sends zero.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import iceoryx2 as iox2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from iceoryx2_haptics import (
    DEFAULT_ROOT,
    TRACK_COASTING,
    TRACK_TRACKING,
    OmniIntentSample,
    OmniPoseSample,
    make_node,
    monotonic_ns,
    open_topic,
)

Vec3 = tuple[float, float, float]


def spring_force(
    position: Vec3, anchor: Vec3, stiffness: float, max_force: float
) -> Vec3:
    """F = -k (p - p0), its magnitude capped at `max_force` (N)."""
    f = [-stiffness * (p - a) for p, a in zip(position, anchor)]
    norm = math.sqrt(sum(x * x for x in f))
    if norm > max_force > 0.0:
        f = [x * max_force / norm for x in f]
    return (f[0], f[1], f[2])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default=DEFAULT_ROOT, help="topic root")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--force", type=float, nargs=3, metavar=("FX", "FY", "FZ"))
    mode.add_argument("--spring", type=float, nargs=3, metavar=("X", "Y", "Z"))
    parser.add_argument("--stiffness", type=float, default=20.0, help="N/m")
    parser.add_argument("--max-force", type=float, default=0.3, help="N")
    parser.add_argument("--rate", type=float, default=200.0, help="intents per second")
    parser.add_argument("--seconds", type=float, help="stop after (default: Ctrl-C)")
    parser.add_argument("--count", type=int, help="stop after this many intents")
    parser.add_argument("--timeout-ms", type=int, default=0)
    parser.add_argument(
        "--wait-for-subscriber",
        type=float,
        default=0.0,
        metavar="S",
        help="first wait up to S seconds for a subscriber (the host, or haptics echo)",
    )
    args = parser.parse_args(argv)
    if not (args.rate > 0 and math.isfinite(args.rate)):
        parser.error("--rate must be positive")

    node = make_node()
    service = open_topic(node, "omni/intent", args.root)
    publisher = (
        service.publisher_builder()
        .backpressure_strategy(iox2.BackpressureStrategy.DiscardData)
        .create()
    )
    poses = None
    if args.spring is not None:
        poses = open_topic(node, "omni/pose", args.root).subscriber_builder().create()

    deadline = time.monotonic() + args.wait_for_subscriber
    while (
        service.dynamic_config.number_of_subscribers == 0
        and time.monotonic() < deadline
    ):
        time.sleep(0.005)

    position: Vec3 | None = None
    period = 1.0 / args.rate
    start = time.monotonic()
    seq = 0
    try:
        while True:
            if args.count is not None and seq >= args.count:
                break
            if args.seconds is not None and time.monotonic() - start >= args.seconds:
                break
            if args.force is not None:
                force = (args.force[0], args.force[1], args.force[2])
            else:
                while poses is not None and (sample := poses.receive()) is not None:
                    pose = OmniPoseSample.from_buffer_copy(sample.payload().contents)
                    tracked = pose.state in (TRACK_TRACKING, TRACK_COASTING)
                    position = tuple(pose.position) if tracked else None  # type: ignore[assignment]
                force = (
                    spring_force(position, args.spring, args.stiffness, args.max_force)
                    if position is not None
                    else (0.0, 0.0, 0.0)
                )
            intent = OmniIntentSample(seq=seq, t_ns=monotonic_ns(), force=force)
            intent.timeout_ms = args.timeout_ms
            publisher.loan_uninit().write_payload(intent).send()
            seq += 1
            # Sleep to the next period on the absolute schedule.
            next_at = start + seq * period
            node.wait(iox2.Duration.from_secs_f64(max(0.0, next_at - time.monotonic())))
    except iox2.NodeWaitFailure:
        pass  # Ctrl-C or SIGTERM: stop sending; the host's timeout zeroes the force
    print(f"{seq} intents sent", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
