"""Checks the JSON summary of a `haptics omni` or `haptics magpen` run (release build).

Usage: ``haptics omni ... --duration 5 | python python/tools/check_haptics_summary.py [--strict]``
(or the same after ``haptics magpen``; the kind is told from the summary's fields).
Without ``--strict`` (CI, a shared machine): the loop ran at its rate, nothing failed, the
timing is sane. With ``--strict``: the benchmark targets (Omni: 1 kHz, host compute p99
≤ 0.2 ms; MagPen: compute p99 ≤ 1 ms; ≤ 1 % deadline misses). Exits 1 with the failed checks
listed.
"""

from __future__ import annotations

import json
import sys
from typing import Any


def omni_checks(s: dict[str, Any], strict: bool) -> dict[str, bool]:
    p99_us, misses, error_mm = (200.0, 0.01, 1.0) if strict else (1000.0, 0.05, 2.0)
    return {
        "1 kHz sensor loop (≥ 950 Hz)": s["frame_rate_hz"] >= 950.0,
        f"frame-to-command latency p99 ≤ {p99_us:.0f} µs": s["latency_us_p99"]
        <= p99_us,
        f"deadline misses ≤ {misses:.0%}": s["deadline_misses"] <= misses * s["frames"],
        f"median tracking error ≤ {error_mm} mm": s["tracking_error_mm_median"]
        <= error_mm,
        "no corrupted frames": s["bad_frames"] == 0,
        "no board fault besides watchdog trips": s["faults"] == s["watchdog_trips"],
        "safe state commanded on exit": s["safe_state_commanded"] is True,
        "outputs written without error": not s["output_errors"],
    }


def magpen_checks(s: dict[str, Any], strict: bool) -> dict[str, bool]:
    p99, misses = (1.0, 0.01) if strict else (5.0, 0.05)
    return {
        "500 Hz loop (≥ 450 Hz)": s["control_rate_hz"] >= 450.0,
        "planning every 10 ms (≥ 95 Hz)": s["plan_rate_hz"] >= 95.0,
        "500 Hz digitizer (≥ 450 Hz)": s["pen_rate_hz"] >= 450.0,
        f"compute p99 ≤ {p99} ms": s["compute_ms_p99"] <= p99,
        f"deadline misses ≤ {misses:.0%}": s["deadline_misses"]
        <= misses * s["control_steps"],
        "no solve failures": s["solve_failures"] == 0,
        "no corrupted frames": s["bad_frames"] == 0,
    }


def main() -> int:
    strict = "--strict" in sys.argv[1:]
    s = json.load(sys.stdin)
    checks = (
        omni_checks(s, strict) if "frame_rate_hz" in s else magpen_checks(s, strict)
    )
    failed = [name for name, ok in checks.items() if not ok]
    print(json.dumps(s, sort_keys=True))
    for name in failed:
        print(f"FAILED: {name}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
