//! The Omni's bring-up checks: magnetometers, current monitors, coils (sign and resistance),
//! the monitors' calibration, the watchdog. See [`super`] for the order and the thresholds'
//! reasons.

use std::time::Duration;

use protocol::device::{Fault, MonitorFaultKind, OmniFrame, SensorFaultKind};
use protocol::{COIL_COUNT, Config, HostMessage, MAGNETOMETER_COUNT, MagDataRate};

use board::{Link, LinkError};

use super::probe::{Heard, Keep, Probe};
use super::{Check, watchdog_check};

/// The coils' names in messages.
const COILS: [&str; COIL_COUNT] = ["x", "y", "z"];
/// Duty of the coil test: ≈ 1 A in a 0.65 Ω Omni-v2 coil at 12 V, ≈ 2 A at 24 V.
pub const TEST_DUTY: f32 = 0.05;
/// Current limit while the self-test runs (A): the test currents stay far below it.
pub const TEST_CURRENT_LIMIT: f32 = 3.0;
/// Smallest |current| (A) that counts as "the coil carries current" at [`TEST_DUTY`].
pub const MIN_TEST_CURRENT: f64 = 0.1;
/// Largest |current| (A) at rest (duty 0) before the monitor's zero is suspect.
pub const MAX_REST_CURRENT: f64 = 0.2;
/// Plausible coil resistances (Ω): the thesis's coils are 0.6–0.7 Ω.
pub const RESISTANCE_RANGE: (f64, f64) = (0.1, 5.0);
/// Plausible background field magnitudes (T): the Earth's 25–65 µT plus the core's remanence,
/// with the tool away from the device.
pub const BACKGROUND_RANGE: (f64, f64) = (10e-6, 300e-6);
/// Share of frames in which a sensor must deliver a new sample.
pub const MIN_FRESH_SHARE: f64 = 0.8;

/// What to do about a current whose sign is opposite to the drive.
const REVERSED_FIX: &str = "set the other DIR polarity (DIR_POLARITY, PositiveIsHigh ↔ \
     PositiveIsLow, in firmware::hardware::omni_board) for this H-bridge, or turn its shunt round \
     (IN+ towards OUTA); swapping the coil leads would flip the field, not the sign the shunt reads";

/// Runs every Omni check on a board whose handshake is done.
pub fn run<L: Link>(probe: &mut Probe<L>) -> Result<Vec<Check>, LinkError> {
    let mut checks = Vec::new();
    probe.send(&HostMessage::Configure(test_config()))?;
    probe.send(&HostMessage::RequestStatus)?;
    let settle = probe.listen(Duration::from_millis(300), Keep::Heartbeat)?;
    checks.push(configuration_check(&settle));

    let rest = probe.listen(Duration::from_millis(1000), Keep::Heartbeat)?;
    let reported = probe.faults.clone();
    for sensor in 0..MAGNETOMETER_COUNT {
        checks.push(sensor_check(sensor, &rest.omni_frames, &reported));
    }
    let monitors: Vec<Check> = (0..COIL_COUNT)
        .map(|k| monitor_check(k, &rest.omni_frames, &reported))
        .collect();
    let monitor_ok: Vec<bool> = monitors
        .iter()
        .map(|c| c.outcome == super::Outcome::Pass)
        .collect();
    checks.extend(monitors);

    // A sensor fault latched after the handshake keeps the coils off: clear it for the drive.
    probe.send(&HostMessage::ClearFault)?;
    probe.listen(Duration::from_millis(30), Keep::Duties([0.0; COIL_COUNT]))?;
    for (k, ok) in monitor_ok.iter().enumerate() {
        if *ok {
            checks.push(coil_check(probe, k)?);
        } else {
            checks.push(Check::skip(
                format!("coil {}", COILS[k]),
                "not driven: its current monitor failed (above)",
            ));
        }
    }
    checks.push(calibration_check(
        &probe.faults[reported.len()..],
        &monitor_ok,
    ));
    checks.push(watchdog_check(probe, Keep::Duties([0.0; COIL_COUNT]))?);
    probe.listen(Duration::from_millis(20), Keep::Duties([0.0; COIL_COUNT]))?;
    Ok(checks)
}

/// ±16 G and the 155 Hz ultra-high-performance mode (the quietest), a 50 ms watchdog, the
/// test's current limit.
fn test_config() -> Config {
    board::omni::OmniSettings {
        mag_data_rate: MagDataRate::Fast155,
        ..board::omni::OmniSettings::live(f64::from(TEST_CURRENT_LIMIT))
    }
    .config()
}

fn configuration_check(heard: &Heard) -> Check {
    let name = "configuration";
    match heard.acks.last() {
        None => Check::fail(
            name,
            "no ConfigAck within 300 ms",
            "the firmware does not answer Configure: reflash it (bash scripts/build-firmware)",
        ),
        Some(ack) if *ack != test_config() => Check::fail(
            name,
            format!("applied {:?}", ack.device),
            "a sensor refused the range or rate, or the firmware limits the current lower: \
             see the magnetometer rows",
        ),
        Some(_) => Check::pass(name, "±16 G, 155 Hz, 3 A limit, 50 ms watchdog applied"),
    }
}

fn sensor_check(
    sensor: usize,
    frames: &[OmniFrame],
    faults: &[protocol::device::FaultReport],
) -> Check {
    let name = format!("magnetometer {sensor}");
    let wiring = format!(
        "check magnetometer {sensor}'s chip select, 3V3 and the shared SPI lines \
         (crates/firmware/BOARD.md, pin map)"
    );
    if let Some(kind) = faults.iter().find_map(|r| match r.fault {
        Fault::SensorFault { sensor: s, kind } if usize::from(s) == sensor => Some(kind),
        _ => None,
    }) {
        let fix = match kind {
            SensorFaultKind::WrongIdentity => {
                format!(
                    "the part on chip select {sensor} is not a LIS3MDL, or MISO is shared with another part"
                )
            }
            _ => wiring,
        };
        return Check::fail(name, format!("reported at boot: {kind}"), fix);
    }
    if frames.is_empty() {
        return Check::fail(
            name,
            "no sensor frames at all",
            "the board streams no frames: reflash it",
        );
    }
    let fresh: Vec<&OmniFrame> = frames
        .iter()
        .filter(|f| f.stale & (1 << sensor) == 0)
        .collect();
    let share = fresh.len() as f64 / frames.len() as f64;
    if share < MIN_FRESH_SHARE {
        return Check::fail(
            name,
            format!("new samples in {:.0} % of frames", 100.0 * share),
            format!(
                "it answers but does not convert (stuck): power-cycle; if it stays, replace it ({wiring})"
            ),
        );
    }
    if fresh.iter().any(|f| f.overflow.any_axis(sensor)) {
        return Check::fail(
            name,
            "saturated at ±16 G",
            "a magnet is next to it: take the tool and any magnet away from the device",
        );
    }
    let fields: Vec<[f64; 3]> = fresh
        .iter()
        .map(|f| f.field_counts[sensor].map(|c| f64::from(f.range.to_tesla(c))))
        .collect();
    let n = fields.len() as f64;
    let mean: [f64; 3] = core::array::from_fn(|a| fields.iter().map(|b| b[a]).sum::<f64>() / n);
    let magnitude = mean.iter().map(|m| m * m).sum::<f64>().sqrt();
    let spread = (0..3)
        .map(|a| fields.iter().map(|b| (b[a] - mean[a]).powi(2)).sum::<f64>() / n)
        .sum::<f64>()
        .sqrt();
    let detail = format!(
        "|B| {:.1} µT, noise {:.2} µT RMS, new samples in {:.0} % of frames",
        magnitude * 1e6,
        spread * 1e6,
        100.0 * share
    );
    if spread == 0.0 {
        return Check::fail(
            name,
            detail,
            "its output never changes (stuck): power-cycle or replace it",
        );
    }
    let (lo, hi) = BACKGROUND_RANGE;
    if !(lo..=hi).contains(&magnitude) {
        return Check::fail(
            name,
            detail,
            format!(
                "expected {:.0}–{:.0} µT of background (the Earth's field): take the tool away; \
                 if it stays, the sensor or its range is wrong",
                lo * 1e6,
                hi * 1e6
            ),
        );
    }
    Check::pass(name, detail)
}

fn monitor_fix(kind: MonitorFaultKind) -> &'static str {
    match kind {
        MonitorFaultKind::Bus => {
            "check SDA/SCL (pins 18/19), their pull-ups to 3.3 V (2.2 kΩ) and the INA226's VS"
        }
        MonitorFaultKind::WrongIdentity => {
            "another part answers at this address: check the INA226's A0/A1 straps (BOARD.md)"
        }
        MonitorFaultKind::CalibrationLost => {
            "the INA226 reset while running: check its 3.3 V supply and decoupling, and that \
             the coil supply's ground is joined at one point"
        }
        MonitorFaultKind::SignReversed => REVERSED_FIX,
    }
}

fn monitor_check(
    coil: usize,
    frames: &[OmniFrame],
    faults: &[protocol::device::FaultReport],
) -> Check {
    let name = format!("current monitor {}", COILS[coil]);
    if let Some(kind) = faults.iter().find_map(|r| match r.fault {
        Fault::CurrentMonitor { coil: c, kind } if usize::from(c) == coil => Some(kind),
        _ => None,
    }) {
        return Check::fail(name, format!("reported: {kind}"), monitor_fix(kind));
    }
    let currents: Vec<f64> = frames
        .iter()
        .map(|f| f64::from(f.coils[coil].current))
        .collect();
    if currents.is_empty() || currents.iter().any(|i| !i.is_finite()) {
        return Check::fail(
            name,
            "no current reading (NaN in the frames)",
            monitor_fix(MonitorFaultKind::Bus),
        );
    }
    let mean = currents.iter().sum::<f64>() / currents.len() as f64;
    if mean.abs() > MAX_REST_CURRENT {
        return Check::fail(
            name,
            format!("{mean:+.3} A at duty 0"),
            "a current flows with the bridge off, or the shunt's sense lines are swapped with \
             another coil's: check the wiring",
        );
    }
    Check::pass(name, format!("{mean:+.3} A at rest"))
}

/// Mean coil current and voltage over the frames of the last half of `heard`.
fn settled(heard: &Heard, coil: usize) -> Option<(f64, f64)> {
    let frames = &heard.omni_frames;
    let tail = &frames[frames.len() / 2..];
    if tail.is_empty() {
        return None;
    }
    let n = tail.len() as f64;
    let i = tail
        .iter()
        .map(|f| f64::from(f.coils[coil].current))
        .sum::<f64>()
        / n;
    let v = tail
        .iter()
        .map(|f| f64::from(f.coils[coil].voltage))
        .sum::<f64>()
        / n;
    (i.is_finite() && v.is_finite()).then_some((i, v))
}

/// The settled current and voltage of `coil` at +[`TEST_DUTY`], then at −[`TEST_DUTY`].
fn drive_both_ways<L: Link>(
    probe: &mut Probe<L>,
    coil: usize,
) -> Result<[Option<(f64, f64)>; 2], LinkError> {
    let mut duties = [0.0; COIL_COUNT];
    let mut points = [None; 2];
    for (point, sign) in points.iter_mut().zip([1.0, -1.0]) {
        duties[coil] = sign * TEST_DUTY;
        let heard = probe.listen(Duration::from_millis(200), Keep::Duties(duties))?;
        *point = settled(&heard, coil);
        probe.listen(Duration::from_millis(60), Keep::Duties([0.0; COIL_COUNT]))?;
    }
    Ok(points)
}

/// Drives one coil at +[`TEST_DUTY`] then −[`TEST_DUTY`]: the current's sign must follow the
/// duty's, and the two points give the resistance `R = (V₊ − V₋) / (I₊ − I₋)` (the monitor's
/// offset cancels).
fn coil_check<L: Link>(probe: &mut Probe<L>, coil: usize) -> Result<Check, LinkError> {
    let name = format!("coil {}", COILS[coil]);
    let mut faults_before = probe.faults.len();
    let mut points = drive_both_ways(probe, coil)?;
    if probe.only_late_trips(faults_before) {
        probe.send(&HostMessage::ClearFault)?;
        faults_before = probe.faults.len();
        points = drive_both_ways(probe, coil)?;
    }
    if let Some(report) = probe.faults[faults_before..].first() {
        let fault = report.fault;
        probe.send(&HostMessage::ClearFault)?;
        return Ok(Check::fail(
            name,
            format!("the board reported a fault while driving it: {fault}"),
            match fault {
                Fault::OverCurrent { .. } => {
                    "more current than the duty should give: a short, or a coil far below 0.1 Ω"
                }
                Fault::BridgeFault { .. } => {
                    "the H-bridge reports a fault: check its supply (VIN) and the coil leads for a short"
                }
                Fault::CurrentMonitor { kind, .. } => monitor_fix(kind),
                _ => "see the fault",
            },
        ));
    }
    let (Some((i_pos, v_pos)), Some((i_neg, v_neg))) = (points[0], points[1]) else {
        return Ok(Check::fail(
            name,
            "no current reading while driven",
            monitor_fix(MonitorFaultKind::Bus),
        ));
    };
    let detail = format!(
        "duty {:+.2} → {i_pos:+.3} A, {:+.2} → {i_neg:+.3} A",
        TEST_DUTY, -TEST_DUTY
    );
    if i_pos.abs() < MIN_TEST_CURRENT && i_neg.abs() < MIN_TEST_CURRENT {
        return Ok(Check::fail(
            name,
            detail,
            "no current: check the coil supply (VIN), the bridge's enable/sleep input, the coil \
             leads, and that this monitor's shunt is in this coil's circuit",
        ));
    }
    if i_pos < 0.0 && i_neg > 0.0 {
        return Ok(Check::fail(
            name,
            format!("{detail}: current sign reversed"),
            REVERSED_FIX,
        ));
    }
    if i_pos <= 0.0 || i_neg >= 0.0 {
        return Ok(Check::fail(
            name,
            format!("{detail}: only one direction drives current"),
            "the bridge conducts one way only: check its DIR wire and the driver",
        ));
    }
    let resistance = (v_pos - v_neg) / (i_pos - i_neg);
    let detail = format!("{detail}, R {resistance:.3} Ω");
    let (lo, hi) = RESISTANCE_RANGE;
    if !(lo..=hi).contains(&resistance) {
        return Ok(Check::fail(
            name,
            detail,
            format!(
                "expected {lo}–{hi} Ω: check the INA226's VBUS wire (the bus voltage), the shunt \
                 value (SHUNT_OHMS) and the coil"
            ),
        ));
    }
    Ok(Check::pass(name, detail))
}

fn calibration_check(
    faults_since_rest: &[protocol::device::FaultReport],
    monitor_ok: &[bool],
) -> Check {
    let name = "monitor calibration";
    let lost = faults_since_rest.iter().find_map(|r| match r.fault {
        Fault::CurrentMonitor {
            coil,
            kind: MonitorFaultKind::CalibrationLost,
        } => Some(usize::from(coil)),
        _ => None,
    });
    match lost {
        Some(coil) => Check::fail(
            name,
            format!(
                "coil {}'s INA226 lost its calibration while its coil was driven",
                COILS.get(coil).unwrap_or(&"?")
            ),
            monitor_fix(MonitorFaultKind::CalibrationLost),
        ),
        None if monitor_ok.iter().all(|ok| *ok) => Check::pass(
            name,
            "every INA226 kept its calibration (the firmware reads it back every 9 ms)",
        ),
        None => Check::skip(name, "a current monitor is out (above)"),
    }
}
