"""The Python iceoryx2 examples against the Rust side of the `haptics` IPC topics.

Python → Rust: `iceoryx2_send_intent.py` publishes intents that `haptics echo omni/intent`
prints. Rust → Python: `ipc-bench --source` publishes poses through `haptics_ipc` that
`iceoryx2_subscribe_pose.py` prints. Both binaries come from `cargo build -p host` (debug or
release, the newer one); the tests that need them are skipped only when they are not built.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "python" / "examples"
sys.path.insert(0, str(EXAMPLES))

import iceoryx2_haptics as ipc
from iceoryx2_send_intent import spring_force


def _binary(name: str) -> Path | None:
    found = [
        p
        for p in (ROOT / "target" / k / name for k in ("release", "debug"))
        if p.exists()
    ]
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


HAPTICS = _binary("haptics")
BENCH = _binary("ipc-bench")
needs_haptics = pytest.mark.skipif(
    HAPTICS is None,
    reason="target/{release,debug}/haptics not built (cargo build -p host)",
)
needs_bench = pytest.mark.skipif(
    BENCH is None,
    reason="target/{release,debug}/ipc-bench not built (cargo build -p host)",
)


def _root(test: str) -> str:
    return f"pytest-{os.getpid()}-{test}/haptics"


def _python(script: str, *args: str) -> list[str]:
    return [sys.executable, str(EXAMPLES / script), *args]


def test_payload_layouts_match_the_rust_ones() -> None:
    for payload, size in ipc.SIZES.items():
        assert ctypes.sizeof(payload) == size, payload.__name__
        assert ctypes.alignment(payload) == 8, payload.__name__
        assert payload.type_name() == f"haptics::{payload.__name__}"
    # Offsets pinned on the Rust side (`field_offsets_match_the_documented_order`).
    assert ipc.OmniFrameSample.field.offset == 24
    assert ipc.OmniFrameSample.device_seq.offset == 264
    assert ipc.OmniFrameSample.stale.offset == 272
    assert ipc.OmniPoseSample.position.offset == 32
    assert ipc.OmniPoseSample.state.offset == 112
    assert ipc.OmniIntentSample.force.offset == 16
    assert ipc.OmniIntentSample.timeout_ms.offset == 40
    assert ipc.MagPenPlanSample.len.offset == 1552
    assert ipc.MagPenReferenceSample.len.offset == 32776
    assert set(ipc.TOPICS) == {
        "omni/frame",
        "omni/pose",
        "omni/command",
        "omni/status",
        "omni/intent",
        "magpen/pen",
        "magpen/plan",
        "magpen/command",
        "magpen/status",
        "magpen/reference",
    }


def test_the_spring_pulls_towards_the_anchor_and_is_capped() -> None:
    assert spring_force((0.0, 0.0, 0.04), (0.0, 0.0, 0.03), 20.0, 1.0) == pytest.approx(
        (0.0, 0.0, -0.2)
    )
    fx, fy, fz = spring_force((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 20.0, 0.3)
    assert (fx, fy, fz) == pytest.approx((-0.3, 0.0, 0.0))


@needs_haptics
def test_python_intents_reach_haptics_echo() -> None:
    root = _root("intent")
    echo = subprocess.Popen(
        [str(HAPTICS), "echo", f"{root}/omni/intent", "--json", "--count", "5"]
        + ["--timeout", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        sender = subprocess.run(
            _python(
                "iceoryx2_send_intent.py", "--root", root, "--force", "0.1", "0", "-0.2"
            )
            + ["--count", "5", "--rate", "200", "--timeout-ms", "50"]
            + ["--wait-for-subscriber", "20"],
            capture_output=True,
            check=False,
            text=True,
            timeout=60,
        )
        assert sender.returncode == 0, sender.stderr
        out, err = echo.communicate(timeout=40)
    finally:
        if echo.poll() is None:
            echo.kill()
    assert echo.returncode == 0, err
    intents = [json.loads(line) for line in out.splitlines()]
    assert [i["seq"] for i in intents] == [0, 1, 2, 3, 4]
    for i in intents:
        assert i["force"] == [0.1, 0.0, -0.2]
        assert i["timeout_ms"] == 50
        assert i["t_ns"] > 0
    assert "5 samples, 0 missed" in err


@needs_bench
def test_rust_poses_reach_the_python_subscriber() -> None:
    root = _root("pose")
    sub = subprocess.Popen(
        _python("iceoryx2_subscribe_pose.py", "--root", root, "--json", "--count", "20")
        + ["--timeout", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # Wait until it has subscribed (it says so on stderr), then publish from Rust.
        assert sub.stderr is not None
        line = sub.stderr.readline()
        assert "subscribed" in line, line
        deadline = time.monotonic() + 30
        out = ""
        while sub.poll() is None and time.monotonic() < deadline:
            source = subprocess.run(
                [
                    str(BENCH),
                    "--source",
                    "--root",
                    root,
                    "--seconds",
                    "0.5",
                    "--rate",
                    "200",
                ],
                capture_output=True,
                check=False,
                text=True,
                timeout=60,
            )
            assert source.returncode == 0, source.stderr
            report = json.loads(source.stdout)
            assert report["published"] == report["sent"] == 100
            assert report["failed"] == report["dropped"] == 0
        out, err = sub.communicate(timeout=30)
    finally:
        if sub.poll() is None:
            sub.kill()
    assert sub.returncode == 0, err
    poses = [json.loads(line) for line in out.splitlines()]
    assert len(poses) == 20
    first = poses[0]["seq"]
    assert [p["seq"] for p in poses] == list(range(first, first + 20))
    for p in poses:
        # ipc-bench --source: position = [seq * 1e-6, 0, 0.02] m, tracking.
        assert p["position"] == pytest.approx([p["seq"] * 1e-6, 0.0, 0.02])
        assert p["axis"] == [0.0, 0.0, 1.0]
        assert p["state"] == ipc.TRACK_TRACKING
    assert "0 missed" in err


@needs_bench
def test_the_python_latency_tool_receives_every_pose_of_the_host_s_publisher() -> None:
    assert BENCH is not None
    tool = ROOT / "python" / "tools" / "ipc_latency_py.py"
    run = subprocess.run(
        [sys.executable, str(tool), "--seconds", "1", "--mode", "wait"]
        + ["--bench", str(BENCH)],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert report["source"]["published"] == 1000, report
    assert report["received"] == 1000 and report["missed"] == 0, report
    latency = report["latency_us"]
    # Nearest-rank percentiles of real, positive latencies, in order.
    assert 0 < latency["p50"] <= latency["p99"] <= latency["p99_9"] <= latency["max"]
