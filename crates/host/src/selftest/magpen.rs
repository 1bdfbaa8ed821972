//! The MagPen's bring-up checks: homing onto the switches, a short move of each axis, the
//! electromagnet and its monitor, the watchdog.

use std::time::{Duration, Instant};

use protocol::device::{Fault, MagPenFrame};
use protocol::{Config, DeviceConfig, HostMessage, MagPenConfig};

use board::{Link, LinkError};

use super::probe::{Keep, Probe};
use super::{Check, watchdog_check};

/// How long homing may take (s): the whole 200 mm travel at the firmware's 20 mm/s, and more.
pub const HOMING_TIMEOUT: Duration = Duration::from_secs(20);
/// The short move: 10 mm along each axis from the homed position (m).
pub const MOVE_M: f32 = 0.01;
/// How close the stage must come to the set-point (m).
pub const MOVE_TOLERANCE_M: f32 = 5e-4;
/// Intensity of the electromagnet test: a quarter of full current.
pub const TEST_INTENSITY: f32 = 0.25;
/// Smallest electromagnet current (A) that counts as "the magnet carries current".
pub const MIN_MAGNET_CURRENT: f64 = 0.05;

/// Slow motion for the test (0.1 m/s, 1 m/s²), the magnet limited to half, a 2 A current
/// limit, a 50 ms watchdog.
fn test_config() -> Config {
    Config {
        watchdog_timeout_us: 50_000,
        status_period_ms: 0,
        device: DeviceConfig::MagPen(MagPenConfig {
            velocity_limit: 0.1,
            acceleration_limit: 1.0,
            intensity_limit: 0.5,
            current_limit: 2.0,
        }),
    }
}

/// Runs every MagPen check on a board whose handshake is done (it homes after the handshake).
pub fn run<L: Link>(probe: &mut Probe<L>) -> Result<Vec<Check>, LinkError> {
    let mut checks = Vec::new();
    probe.send(&HostMessage::Configure(test_config()))?;
    let start = Instant::now();
    let homing = probe.listen_until(HOMING_TIMEOUT, Keep::Heartbeat, |h| {
        h.stage_frames.last().is_some_and(|f| f.homed)
    })?;
    checks.push(match homing.acks.last() {
        Some(_) => Check::pass(
            "configuration",
            "0.1 m/s, 1 m/s², intensity ≤ 0.5, 2 A limit applied",
        ),
        None => Check::fail(
            "configuration",
            "no ConfigAck",
            "the firmware does not answer Configure: reflash it (bash scripts/build-firmware)",
        ),
    });
    let Some(home) = homing.stage_frames.last().filter(|f| f.homed).copied() else {
        let fault = probe.faults.last().map(|r| r.fault);
        checks.push(Check::fail(
            "home switches",
            match fault {
                Some(f) => format!("not homed; the board reported: {f}"),
                None => format!("not homed within {} s", HOMING_TIMEOUT.as_secs()),
            },
            "check both home switches (normally open, to GND, BOARD.md: MagPen home switches), \
             the stepper drivers' supply and enable, and that each axis moves towards its switch",
        ));
        return Ok(checks);
    };
    checks.push(Check::pass(
        "home switches",
        format!(
            "both axes homed in {:.1} s, at ({:.1}, {:.1}) mm",
            start.elapsed().as_secs_f64(),
            home.position[0] * 1e3,
            home.position[1] * 1e3
        ),
    ));
    for axis in 0..2 {
        checks.push(move_check(probe, &home, axis)?);
    }
    checks.push(magnet_check(probe, &home)?);
    checks.push(watchdog_check(probe, Keep::Stage(home.position, 0.0))?);
    probe.listen(Duration::from_millis(20), Keep::Stage(home.position, 0.0))?;
    Ok(checks)
}

fn move_check<L: Link>(
    probe: &mut Probe<L>,
    home: &MagPenFrame,
    axis: usize,
) -> Result<Check, LinkError> {
    let name = format!("{} axis", ["x", "y"][axis]);
    let mut target = home.position;
    target[axis] += MOVE_M;
    let reached = |f: &MagPenFrame| {
        (0..2).all(|a| (f.position[a] - target[a]).abs() < MOVE_TOLERANCE_M)
            && f.velocity.iter().all(|v| v.abs() < 1e-3)
    };
    let start = Instant::now();
    let heard = probe.listen_until(Duration::from_secs(3), Keep::Stage(target, 0.0), |h| {
        h.stage_frames.last().is_some_and(reached)
    })?;
    let out_s = start.elapsed().as_secs_f64();
    let back = probe.listen_until(
        Duration::from_secs(3),
        Keep::Stage(home.position, 0.0),
        |h| {
            h.stage_frames.last().is_some_and(|f| {
                (0..2).all(|a| (f.position[a] - home.position[a]).abs() < MOVE_TOLERANCE_M)
            })
        },
    )?;
    if let Some(r) = heard.faults.iter().chain(&back.faults).next() {
        return Ok(Check::fail(
            name,
            format!("the board reported a fault while moving: {}", r.fault),
            match r.fault {
                Fault::StageLimit { .. } => {
                    "a limit switch closed during a 10 mm move: check the switch wiring for noise \
                     and that the switch is at the negative end of this axis"
                }
                _ => "see the fault",
            },
        ));
    }
    match heard.stage_frames.last() {
        Some(f) if reached(f) => Ok(Check::pass(
            name,
            format!("{:.0} mm out in {out_s:.2} s, and back", MOVE_M * 1e3,),
        )),
        last => Ok(Check::fail(
            name,
            match last {
                Some(f) => format!(
                    "set-point +{:.0} mm not reached in 3 s: at {:.2} mm",
                    MOVE_M * 1e3,
                    (f.position[axis] - home.position[axis]) * 1e3
                ),
                None => "no stage frames".into(),
            },
            "check the stepper driver's STEP/DIR wiring (BOARD.md) and its supply",
        )),
    }
}

fn magnet_check<L: Link>(probe: &mut Probe<L>, home: &MagPenFrame) -> Result<Check, LinkError> {
    let name = "electromagnet";
    let magnet_on = |probe: &mut Probe<L>| -> Result<_, LinkError> {
        let keep = Keep::Stage(home.position, TEST_INTENSITY);
        let on = probe.listen(Duration::from_millis(300), keep)?;
        probe.listen(Duration::from_millis(50), Keep::Stage(home.position, 0.0))?;
        Ok(on)
    };
    let before = probe.faults.len();
    let mut on = magnet_on(probe)?;
    if probe.only_late_trips(before) {
        probe.send(&HostMessage::ClearFault)?;
        on = magnet_on(probe)?;
    }
    if let Some(r) = on.faults.first() {
        return Ok(Check::fail(
            name,
            format!("the board reported a fault with the magnet on: {}", r.fault),
            "check the electromagnet's wiring for a short and its monitor (BOARD.md)",
        ));
    }
    let tail = &on.stage_frames[on.stage_frames.len() / 2..];
    let currents: Vec<f64> = tail.iter().map(|f| f64::from(f.coil.current)).collect();
    if currents.is_empty() || currents.iter().any(|i| !i.is_finite()) {
        return Ok(Check::fail(
            name,
            "no current reading",
            "check the INA226's SDA/SCL (pins 18/19), pull-ups and supply",
        ));
    }
    let mean = currents.iter().sum::<f64>() / currents.len() as f64;
    let detail = format!("intensity {TEST_INTENSITY:.2} → {mean:.3} A");
    if mean < MIN_MAGNET_CURRENT {
        return Ok(Check::fail(
            name,
            detail,
            "no current: check the magnet's supply, its driver and the shunt's sense lines",
        ));
    }
    Ok(Check::pass(name, detail))
}
