"""The `haptics` host's iceoryx2 topics from Python (the `iceoryx2` PyPI package, 0.10).

Mirrors `crates/haptics-ipc/src/payloads.rs` exactly: each payload is a `ctypes.Structure` with the
same fields, order, sizes and iceoryx2 type name (`haptics::<Name>`), and `QOS` holds the
quality of service every participant must open a service with (iceoryx2 refuses a
participant whose type name, size, alignment or overflow behaviour differ).

Times `t_ns` are `CLOCK_MONOTONIC` nanoseconds, the same clock the host uses
(`monotonic_ns()`). Units: SI (m, m/s, N, A, V, T), temperatures in degC.

    import iceoryx2 as iox2
    from iceoryx2_haptics import OmniPoseSample, make_node, open_topic

    node = make_node()
    service = open_topic(node, "omni/pose")
    subscriber = service.subscriber_builder().create()
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from typing import Any

import iceoryx2 as iox2

DEFAULT_ROOT = "haptics"
PLAN_MAX = 32
REFERENCE_MAX = 2048
DEFAULT_INTENT_TIMEOUT_MS = 100

TRACK_LOST, TRACK_ACQUIRED, TRACK_TRACKING, TRACK_COASTING = 0, 1, 2, 3
TRACK_STATES = {0: "lost", 1: "acquired", 2: "tracking", 3: "coasting"}

F64 = ctypes.c_double
U8 = ctypes.c_uint8
U32 = ctypes.c_uint32
U64 = ctypes.c_uint64


def _v(n: int) -> Any:
    return F64 * n


class _Payload(ctypes.Structure):
    """Common helpers; subclasses set `_fields_` and `TYPE_NAME`."""

    TYPE_NAME = ""

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 type name (what `get_type_name` asks for)."""
        return cls.TYPE_NAME

    def to_dict(self) -> dict[str, Any]:
        """Every field but `reserved`, arrays as (nested) lists."""
        out: dict[str, Any] = {}
        for name, _ in self._fields_:  # type: ignore[misc]
            if name != "reserved":
                out[name] = _plain(getattr(self, name))
        return out


def _plain(value: Any) -> Any:
    if isinstance(value, ctypes.Array):
        return [_plain(v) for v in value]
    return value


class OmniFrameSample(_Payload):
    """`omni/frame`: one sensor frame (T in each sensor's frame, coil A and V)."""

    TYPE_NAME = "haptics::OmniFrameSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("timestamp_us", U64),
        ("field", _v(3) * 8),
        ("coil_current", _v(3)),
        ("coil_voltage", _v(3)),
        ("device_seq", U32),
        ("overflow", U32),
        ("stale", U8),
        ("reserved", U8 * 7),
    ]


class OmniPoseSample(_Payload):
    """`omni/pose`: the tracked tool (m, unit axis, m/s; device frame)."""

    TYPE_NAME = "haptics::OmniPoseSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("latency_ns", U64),
        ("chi2_per_dof", F64),
        ("position", _v(3)),
        ("axis", _v(3)),
        ("velocity", _v(3)),
        ("frame_seq", U32),
        ("iterations", U32),
        ("state", U8),
        ("reserved", U8 * 7),
    ]


class OmniCommandSample(_Payload):
    """`omni/command`: requested and commanded force (N), coil currents (A)."""

    TYPE_NAME = "haptics::OmniCommandSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("latency_ns", U64),
        ("force_requested", _v(3)),
        ("force_commanded", _v(3)),
        ("currents", _v(3)),
        ("frame_seq", U32),
        ("status", U8),
        ("reserved", U8 * 3),
    ]


class OmniStatusSample(_Payload):
    """`omni/status`: loop rate, latency percentiles, counters, coil temperatures."""

    TYPE_NAME = "haptics::OmniStatusSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("loop_hz", F64),
        ("latency_p50_us", F64),
        ("latency_p99_us", F64),
        ("latency_max_us", F64),
        ("deadline_misses", U64),
        ("frames", U64),
        ("bad_frames", U64),
        ("ipc_dropped", U64),
        ("coil_temperature_c", _v(3)),
        ("fault", U32),
        ("reserved", U8 * 4),
    ]


class OmniIntentSample(_Payload):
    """`omni/intent` (to the host): a force on the tool (N, device frame)."""

    TYPE_NAME = "haptics::OmniIntentSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("force", _v(3)),
        ("timeout_ms", U32),
        ("reserved", U8 * 4),
    ]


class MagPenPenSample(_Payload):
    """`magpen/pen`: pen tip measured and filtered (m), velocity (m/s), contact."""

    TYPE_NAME = "haptics::MagPenPenSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("position", _v(2)),
        ("filtered_position", _v(2)),
        ("velocity", _v(2)),
        ("contact", U8),
        ("reserved", U8 * 7),
    ]


class MagPenPlanSample(_Payload):
    """`magpen/plan`: the MPCC horizon, `len` stages."""

    TYPE_NAME = "haptics::MagPenPlanSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("magnet", _v(2) * PLAN_MAX),
        ("pen", _v(2) * PLAN_MAX),
        ("theta", _v(PLAN_MAX)),
        ("intensity", _v(PLAN_MAX)),
        ("len", U32),
        ("reserved", U8 * 4),
    ]


class MagPenCommandSample(_Payload):
    """`magpen/command`: stage set-point (m, m/s), intensity, compute time (ns)."""

    TYPE_NAME = "haptics::MagPenCommandSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("stage_position", _v(2)),
        ("stage_velocity", _v(2)),
        ("intensity", F64),
        ("compute_ns", U64),
        ("planned", U8),
        ("reserved", U8 * 7),
    ]


class MagPenStatusSample(_Payload):
    """`magpen/status`: rates, compute percentiles, counters."""

    TYPE_NAME = "haptics::MagPenStatusSample"
    _fields_ = [
        ("seq", U64),
        ("t_ns", U64),
        ("loop_hz", F64),
        ("plan_hz", F64),
        ("pen_hz", F64),
        ("compute_p50_us", F64),
        ("compute_p99_us", F64),
        ("compute_max_us", F64),
        ("deadline_misses", U64),
        ("solve_failures", U64),
        ("faults", U64),
        ("ipc_dropped", U64),
    ]


class MagPenReferenceSample(_Payload):
    """`magpen/reference` (to the host): a path of `len` vertices (m, MagPen frame)."""

    TYPE_NAME = "haptics::MagPenReferenceSample"
    _fields_ = [
        ("seq", U64),
        ("points", _v(2) * REFERENCE_MAX),
        ("len", U32),
        ("closed", U8),
        ("reserved", U8 * 3),
    ]


@dataclass(frozen=True)
class Qos:
    """A topic's iceoryx2 settings (see `haptics_ipc::Qos`)."""

    safe_overflow: bool
    buffer: int
    history: int
    # One publisher on a host topic: the host (a second host on the root is refused).
    max_publishers: int = 1
    max_subscribers: int = 8


def _stream(buffer: int) -> Qos:
    return Qos(safe_overflow=False, buffer=buffer, history=0)


def _state(buffer: int) -> Qos:
    return Qos(safe_overflow=True, buffer=buffer, history=1)


def _input(buffer: int, history: int) -> Qos:
    # Inputs come from other processes, several at once if need be.
    return Qos(safe_overflow=True, buffer=buffer, history=history, max_publishers=4)


# topic below the root -> (payload type, QoS); the table of crates/haptics-ipc/src/payloads.rs.
TOPICS: dict[str, tuple[type[_Payload], Qos]] = {
    "omni/frame": (OmniFrameSample, _stream(1024)),
    "omni/pose": (OmniPoseSample, _state(1024)),
    "omni/command": (OmniCommandSample, _stream(1024)),
    "omni/status": (OmniStatusSample, _state(16)),
    "omni/intent": (OmniIntentSample, _input(64, 0)),
    "magpen/pen": (MagPenPenSample, _stream(512)),
    "magpen/plan": (MagPenPlanSample, _state(128)),
    "magpen/command": (MagPenCommandSample, _stream(512)),
    "magpen/status": (MagPenStatusSample, _state(16)),
    "magpen/reference": (MagPenReferenceSample, _input(4, 1)),
}

# Sizes pinned on the Rust side (`layouts_are_pinned_and_have_no_implicit_padding`).
SIZES = {
    OmniFrameSample: 280,
    OmniPoseSample: 120,
    OmniCommandSample: 104,
    OmniStatusSample: 112,
    OmniIntentSample: 48,
    MagPenPenSample: 72,
    MagPenPlanSample: 1560,
    MagPenCommandSample: 72,
    MagPenStatusSample: 96,
    MagPenReferenceSample: 32784,
}


def monotonic_ns() -> int:
    """`CLOCK_MONOTONIC` in ns: the clock of every `t_ns`, shared by all processes."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def make_node() -> Any:
    """One iceoryx2 node for this process; quiet unless `IOX2_LOG_LEVEL` says otherwise."""
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    return iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)


def open_topic(node: Any, topic: str, root: str = DEFAULT_ROOT) -> Any:
    """Opens (or creates) `root/topic` with its payload type and QoS."""
    payload, qos = TOPICS[topic]
    return (
        node.service_builder(iox2.ServiceName.new(f"{root}/{topic}"))
        .publish_subscribe(payload)
        .enable_safe_overflow(qos.safe_overflow)
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .open_or_create()
    )
