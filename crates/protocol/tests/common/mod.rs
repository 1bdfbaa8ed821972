//! Shared test fixtures: one sample of every message variant, hand-built frames following the
//! documented layout, and proptest strategies over arbitrary messages.
#![allow(dead_code)]

use arbitrary::{Arbitrary, Unstructured};
use proptest::prelude::*;
use protocol::device::{
    ClampReason, ClampReport, CoilSample, DeviceHello, DeviceKind, Fault, FaultReport, LoopBudget,
    MagPenFrame, MonitorFaultKind, OmniFrame, OverflowFlags, SensorFaultKind, Status,
};
use protocol::host::{CoilCurrents, CoilDuties, HostHello, StageSetpoint};
use protocol::{
    CRC, Config, DeviceConfig, DeviceMessage, Heartbeat, HostMessage, MAX_FRAME_LEN, MagDataRate,
    MagPenConfig, MagRange, OmniConfig, PROTOCOL_VERSION, SoftwareVersion,
};

/// Index of a device message's variant; exhaustive, so a new variant fails to compile here
/// until it gets a sample.
pub fn device_variant(m: &DeviceMessage) -> usize {
    match m {
        DeviceMessage::Hello(_) => 0,
        DeviceMessage::Heartbeat(_) => 1,
        DeviceMessage::OmniFrame(_) => 2,
        DeviceMessage::MagPenFrame(_) => 3,
        DeviceMessage::Fault(_) => 4,
        DeviceMessage::ConfigAck(_) => 5,
        DeviceMessage::Status(_) => 6,
    }
}
pub const DEVICE_VARIANTS: usize = 7;

/// Index of a host message's variant; exhaustive like [`device_variant`].
pub fn host_variant(m: &HostMessage) -> usize {
    match m {
        HostMessage::Hello(_) => 0,
        HostMessage::Heartbeat(_) => 1,
        HostMessage::SetCoilCurrents(_) => 2,
        HostMessage::SetCoilDuties(_) => 3,
        HostMessage::SetStage(_) => 4,
        HostMessage::Configure(_) => 5,
        HostMessage::ClearFault => 6,
        HostMessage::RequestStatus => 7,
    }
}
pub const HOST_VARIANTS: usize = 8;

/// Index of a fault's variant; exhaustive.
pub fn fault_variant(f: &Fault) -> usize {
    match f {
        Fault::OverTemperature { .. } => 0,
        Fault::OverCurrent { .. } => 1,
        Fault::Watchdog { .. } => 2,
        Fault::SensorFault { .. } => 3,
        Fault::StageLimit { .. } => 4,
        Fault::CurrentMonitor { .. } => 5,
        Fault::BridgeFault { .. } => 6,
    }
}
pub const FAULT_VARIANTS: usize = 7;

pub fn omni_config() -> Config {
    Config {
        watchdog_timeout_us: 50_000,
        status_period_ms: 100,
        device: DeviceConfig::Omni(OmniConfig {
            mag_range: MagRange::Gauss16,
            mag_data_rate: MagDataRate::Fast1000,
            current_limit: 15.0,
            max_coil_temperature: 60.0,
        }),
    }
}

pub fn magpen_config() -> Config {
    Config {
        watchdog_timeout_us: 20_000,
        status_period_ms: 0,
        device: DeviceConfig::MagPen(MagPenConfig {
            velocity_limit: 0.5,
            acceleration_limit: 10.0,
            intensity_limit: 1.0,
            current_limit: 3.0,
        }),
    }
}

pub fn omni_frame() -> OmniFrame {
    let mut field_counts = [[0i16; 3]; 8];
    for (i, s) in field_counts.iter_mut().enumerate() {
        *s = [i as i16 * 100 - 350, -(i as i16) * 7, 1711];
    }
    let mut overflow = OverflowFlags::NONE;
    overflow.set(3, 2, true);
    OmniFrame {
        seq: 42,
        timestamp_us: 1_234_567,
        field_counts,
        overflow,
        stale: 0b0000_0100,
        range: MagRange::Gauss16,
        coils: [
            CoilSample {
                voltage: 7.5,
                current: 11.2,
            },
            CoilSample {
                voltage: -3.0,
                current: -4.5,
            },
            CoilSample::default(),
        ],
    }
}

/// The Omni frame whose every varint is as long as it can be: the largest message there is.
pub fn worst_case_omni_frame() -> DeviceMessage {
    DeviceMessage::OmniFrame(OmniFrame {
        seq: u32::MAX,
        timestamp_us: u64::MAX,
        field_counts: [[i16::MIN; 3]; 8],
        overflow: OverflowFlags(u32::MAX),
        stale: 0xFF,
        range: MagRange::Gauss4,
        coils: [CoilSample {
            voltage: f32::MAX,
            current: f32::MIN,
        }; 3],
    })
}

pub fn device_samples() -> Vec<DeviceMessage> {
    let faults = [
        Fault::OverTemperature {
            coil: 2,
            temperature: 61.5,
        },
        Fault::OverCurrent {
            coil: 0,
            current: -16.0,
        },
        Fault::Watchdog {
            silent_for_us: 51_000,
        },
        Fault::SensorFault {
            sensor: 7,
            kind: SensorFaultKind::WrongIdentity,
        },
        Fault::StageLimit { axis: 1 },
        Fault::CurrentMonitor {
            coil: 1,
            kind: MonitorFaultKind::CalibrationLost,
        },
        Fault::BridgeFault { coil: 2 },
    ];
    let mut v = vec![
        DeviceMessage::Hello(DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::Omni,
            hardware_revision: 2,
            firmware: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 3,
            },
            device_id: 0x0123_4567_89AB_CDEF,
            simulated: false,
        }),
        DeviceMessage::Hello(DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::MagPen,
            hardware_revision: 1,
            firmware: SoftwareVersion {
                major: 1,
                minor: 0,
                patch: 0,
            },
            device_id: 7,
            simulated: true,
        }),
        DeviceMessage::Heartbeat(Heartbeat {
            seq: 9,
            uptime_us: 10_000_000,
        }),
        DeviceMessage::OmniFrame(omni_frame()),
        worst_case_omni_frame(),
        DeviceMessage::MagPenFrame(MagPenFrame {
            seq: 3,
            timestamp_us: 99,
            steps: [-12_800, 6_400],
            position: [-0.02, 0.01],
            velocity: [0.1, -0.05],
            homed: true,
            intensity: 0.75,
            coil: CoilSample {
                voltage: 9.0,
                current: 1.5,
            },
        }),
        DeviceMessage::ConfigAck(omni_config()),
        DeviceMessage::ConfigAck(magpen_config()),
        DeviceMessage::Status(Status {
            timestamp_us: 5_000_000,
            config: omni_config(),
            loop_budget: LoopBudget {
                cycles_max: 410_000,
                cycles_mean: 250_000,
                cycles_available: 600_000,
                overruns: 0,
            },
            outputs_enabled: true,
            latched_fault: None,
            clamped_commands: 12,
            last_clamp: Some(ClampReport {
                seq: 1_000,
                reason: ClampReason::Thermal,
            }),
            rejected_commands: 1,
            decode_errors: 2,
        }),
        DeviceMessage::Status(Status {
            timestamp_us: 6_000_000,
            config: magpen_config(),
            loop_budget: LoopBudget::default(),
            outputs_enabled: false,
            latched_fault: Some(faults[2]),
            clamped_commands: 0,
            last_clamp: None,
            rejected_commands: 0,
            decode_errors: 0,
        }),
    ];
    for (i, fault) in faults.into_iter().enumerate() {
        v.push(DeviceMessage::Fault(FaultReport {
            timestamp_us: 1_000 + i as u64,
            fault,
        }));
    }
    v
}

pub fn host_samples() -> Vec<HostMessage> {
    vec![
        HostMessage::Hello(HostHello {
            protocol: PROTOCOL_VERSION,
            software: SoftwareVersion {
                major: 0,
                minor: 1,
                patch: 0,
            },
        }),
        HostMessage::Heartbeat(Heartbeat {
            seq: 1,
            uptime_us: 2,
        }),
        HostMessage::SetCoilCurrents(CoilCurrents {
            seq: 100,
            currents: [1.5, -2.25, 0.0],
        }),
        HostMessage::SetCoilDuties(CoilDuties {
            seq: 101,
            duties: [0.5, -1.0, 1.0],
        }),
        HostMessage::SetStage(StageSetpoint {
            seq: 102,
            position: [0.05, -0.03],
            velocity: [0.2, 0.0],
            intensity: 0.6,
        }),
        worst_case_stage_setpoint(),
        HostMessage::Configure(omni_config()),
        HostMessage::Configure(magpen_config()),
        HostMessage::ClearFault,
        HostMessage::RequestStatus,
    ]
}

/// A host message of the largest size a host message can have.
pub fn worst_case_stage_setpoint() -> HostMessage {
    HostMessage::SetStage(StageSetpoint {
        seq: u32::MAX,
        position: [f32::MAX; 2],
        velocity: [f32::MIN; 2],
        intensity: 1.0,
    })
}

/// The postcard bytes of a value (the payload of its frame).
pub fn payload<T: serde::Serialize>(value: &T) -> Vec<u8> {
    let mut buf = [0u8; 512];
    postcard::to_slice(value, &mut buf).unwrap().to_vec()
}

/// A raw frame built by hand from the layout in README.md: major, minor, direction, payload,
/// CRC-32C little-endian over everything before it.
pub fn raw_frame(major: u8, minor: u8, direction: u8, payload: &[u8]) -> Vec<u8> {
    let mut raw = vec![major, minor, direction];
    raw.extend_from_slice(payload);
    let crc = CRC.checksum(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    raw
}

/// COBS-stuffs a raw frame and appends the delimiter.
pub fn wire(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; cobs::max_encoding_length(raw.len()) + 1];
    let n = cobs::encode(raw, &mut out);
    out.truncate(n);
    out.push(0);
    out
}

/// Encodes with the crate under test into a fresh vector.
pub fn encoded<M: protocol::Message>(m: &M) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    protocol::encode(m, &mut buf).unwrap().to_vec()
}

/// Any value of `T` the `arbitrary` derive can build: every variant, and floats from raw bit
/// patterns (NaN with any payload, infinities, subnormals, −0).
pub fn arb<T: for<'a> Arbitrary<'a> + std::fmt::Debug>() -> impl Strategy<Value = T> {
    proptest::collection::vec(any::<u8>(), 0..600)
        .prop_filter_map("arbitrary rejected the bytes", |bytes| {
            T::arbitrary(&mut Unstructured::new(&bytes)).ok()
        })
}
