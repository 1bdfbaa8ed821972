//! `haptics selftest`: the bring-up check a new user runs once after flashing a board, and
//! again whenever something is rewired. It talks the raw protocol ([`probe::Probe`]) so that
//! it sees what the live sessions hide (a watchdog trip, a fault at connection), runs the
//! checks of the board's kind and prints one row per check — pass, fail, or skip (it could not
//! run because of a failure above), what was measured, and for each failure what to fix.
//!
//! **Omni** ([`omni`]): identity; the configuration is applied (±16 G, 155 Hz, a 3 A limit,
//! a 50 ms watchdog); every magnetometer answers, delivers new samples and reads a plausible
//! background (take the tool away first); every current monitor reads and is near 0 A at
//! rest; each coil driven at duty ±[`omni::TEST_DUTY`] in turn: the current's sign follows the
//! duty's and the resistance `(V₊ − V₋)/(I₊ − I₋)` is plausible; no INA226 lost its
//! calibration; the watchdog trips within its timeout when the host falls silent and the
//! board recovers after `ClearFault`.
//!
//! **MagPen** ([`magpen`]): identity; homing onto both switches; a 10 mm move of each axis
//! and back; the electromagnet at intensity 0.25 draws current; the watchdog.
//!
//! With `--device sim` the virtual Omni-v2 is tested (`sim:magpen`: the virtual MagPen), and
//! `--sim-fault` builds it with a hardware fault ([`sim::SimFault`]), so that each failure
//! and its message can be seen, and tested, without hardware.
//!
//! Exit status: 0 when every check passed, 1 when one failed (or the board could not be
//! reached), 2 for a usage error.

use std::fmt::Write as _;
use std::time::Duration;

use clap::Args;
use protocol::device::{DeviceHello, DeviceKind, Fault};
use protocol::{HostMessage, ProtocolVersion};
use serde_json::json;

use board::{ConnectError, Link, LinkError, SerialLink, SimLink, connect};

pub mod magpen;
pub mod omni;
pub mod probe;

use probe::{Keep, Probe};

/// `haptics selftest` flags.
#[derive(Args, Debug, Clone)]
pub struct SelftestArgs {
    /// The board: a serial port (`/dev/ttyACM0`), `sim` (the virtual Omni-v2) or `sim:magpen`
    /// (the virtual MagPen).
    #[arg(long)]
    pub device: String,
    /// Build the virtual Omni with this hardware fault (repeatable): reversed-dir,
    /// missing-sensor=N, stuck-sensor=N, stuck-i2c, ina-reset[=x|y|z].
    #[arg(long = "sim-fault", value_name = "FAULT")]
    pub sim_faults: Vec<sim::SimFault>,
    /// Seed of the virtual board's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the results as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// What became of one check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// It passed.
    Pass,
    /// It failed: the row says what to fix.
    Fail,
    /// It could not run because of a failure above (a coil whose monitor is out, the watchdog
    /// while another fault stays latched); not counted as a failure of its own.
    Skip,
}

impl Outcome {
    /// `pass`, `FAIL`, `skip`: the table's column.
    pub fn label(self) -> &'static str {
        match self {
            Self::Pass => "pass",
            Self::Fail => "FAIL",
            Self::Skip => "skip",
        }
    }
}

/// One check's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Check {
    /// What was checked (`coil x`, `magnetometer 3`).
    pub name: String,
    /// Passed, failed or skipped.
    pub outcome: Outcome,
    /// What was measured or seen.
    pub detail: String,
    /// For a failure: what to do about it.
    pub fix: Option<String>,
}

impl Check {
    /// A passed check.
    pub fn pass(name: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            outcome: Outcome::Pass,
            detail: detail.into(),
            fix: None,
        }
    }

    /// A failed check and its fix.
    pub fn fail(
        name: impl Into<String>,
        detail: impl Into<String>,
        fix: impl Into<String>,
    ) -> Self {
        Self {
            name: name.into(),
            outcome: Outcome::Fail,
            detail: detail.into(),
            fix: Some(fix.into()),
        }
    }

    /// A check that could not run, and why (a failure above).
    pub fn skip(name: impl Into<String>, why: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            outcome: Outcome::Skip,
            detail: why.into(),
            fix: None,
        }
    }
}

/// The self-test of one board.
#[derive(Clone, Debug)]
pub struct Report {
    /// The board as `--device` named it.
    pub device: String,
    /// Its identity (`None` when the handshake failed).
    pub hello: Option<DeviceHello>,
    /// The version both sides speak.
    pub protocol: Option<ProtocolVersion>,
    /// Faults injected into a virtual board.
    pub sim_faults: Vec<sim::SimFault>,
    /// The checks, in the order they ran.
    pub checks: Vec<Check>,
}

impl Report {
    /// How many checks failed.
    pub fn failed(&self) -> usize {
        self.checks
            .iter()
            .filter(|c| c.outcome == Outcome::Fail)
            .count()
    }

    /// The table for people: one row per check, the fix under each failure.
    pub fn to_text(&self) -> String {
        let mut out = format!("haptics selftest: {}", self.device);
        if !self.sim_faults.is_empty() {
            let faults: Vec<String> = self.sim_faults.iter().map(ToString::to_string).collect();
            let _ = write!(out, " (injected: {})", faults.join(", "));
        }
        out.push('\n');
        let width = self
            .checks
            .iter()
            .map(|c| c.name.chars().count())
            .max()
            .unwrap_or(0);
        for c in &self.checks {
            let verdict = c.outcome.label();
            let pad = width - c.name.chars().count();
            let _ = writeln!(
                out,
                "  {}{}  {verdict}  {}",
                c.name,
                " ".repeat(pad),
                c.detail
            );
            if let Some(fix) = &c.fix {
                let _ = writeln!(out, "  {}        fix: {fix}", " ".repeat(width));
            }
        }
        let skipped = self
            .checks
            .iter()
            .filter(|c| c.outcome == Outcome::Skip)
            .count();
        let _ = write!(
            out,
            "{} checks, {} failed",
            self.checks.len(),
            self.failed()
        );
        if skipped > 0 {
            let _ = write!(out, ", {skipped} skipped");
        }
        out.push('\n');
        out
    }

    /// The same as JSON: `{"device", "identity", "protocol", "sim_faults", "checks": [{name,
    /// result: pass|fail|skip, detail, fix}], "failed"}`.
    pub fn to_json(&self) -> serde_json::Value {
        json!({
            "device": self.device,
            "identity": self.hello.map(|h| json!({
                "kind": board::handshake::kind_name(h.kind),
                "hardware_revision": h.hardware_revision,
                "firmware": format!("{}.{}.{}", h.firmware.major, h.firmware.minor, h.firmware.patch),
                "device_id": format!("{:016x}", h.device_id),
                "simulated": h.simulated,
            })),
            "protocol": self.protocol.map(|p| format!("{}.{}", p.major, p.minor)),
            "sim_faults": self.sim_faults.iter().map(ToString::to_string).collect::<Vec<_>>(),
            "checks": self.checks.iter().map(|c| json!({
                "name": c.name,
                "result": c.outcome.label().to_ascii_lowercase(),
                "detail": c.detail,
                "fix": c.fix,
            })).collect::<Vec<_>>(),
            "failed": self.failed(),
        })
    }
}

/// Why the self-test could not run, or that it ran and found failures.
#[derive(Debug, thiserror::Error)]
pub enum SelftestError {
    /// `--sim-fault` with a board it does not apply to.
    #[error("--sim-fault applies to the virtual Omni (--device sim), not to {0}")]
    FaultWithoutSim(String),
    /// The serial port could not be opened.
    #[error("--device {0}")]
    Open(#[from] board::OpenError),
    /// The virtual Omni could not be built.
    #[error("virtual Omni: {0}")]
    VirtualOmni(#[from] firmware::omni::ConfigError),
    /// The virtual MagPen could not be built.
    #[error("virtual MagPen: {0}")]
    VirtualMagPen(#[from] firmware::magpen::StageConfigError),
    /// The handshake failed.
    #[error(transparent)]
    Connect(#[from] ConnectError),
    /// The link failed mid-test.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Checks failed (the report says which).
    #[error("{failed} of {total} checks failed")]
    Failed {
        /// Failed checks.
        failed: usize,
        /// All checks.
        total: usize,
    },
}

/// The watchdog check shared by both boards: silence for three timeouts must bring a
/// [`Fault::Watchdog`]; after `ClearFault` the board's status must show its outputs enabled
/// and no latched fault again. `keep` is what keeps the board alive before and after.
fn watchdog_check<L: Link>(probe: &mut Probe<L>, keep: Keep) -> Result<Check, LinkError> {
    let name = "watchdog";
    // A fault that stays latched (its cause persists) would hide the trip: the first fault
    // wins. Clear what can be cleared and look.
    probe.send(&HostMessage::ClearFault)?;
    probe.listen(Duration::from_millis(30), keep)?;
    probe.send(&HostMessage::RequestStatus)?;
    let before =
        probe.listen_until(Duration::from_millis(300), keep, |h| !h.statuses.is_empty())?;
    if let Some(fault) = before.statuses.last().and_then(|s| s.latched_fault) {
        return Ok(Check::skip(
            name,
            format!("not tested: the board keeps a fault latched ({fault})"),
        ));
    }
    let silent = probe.listen_until(Duration::from_millis(150), Keep::Silent, |h| {
        h.faults
            .iter()
            .any(|r| matches!(r.fault, Fault::Watchdog { .. }))
    })?;
    let Some(silent_for_us) = silent.faults.iter().find_map(|r| match r.fault {
        Fault::Watchdog { silent_for_us } => Some(silent_for_us),
        _ => None,
    }) else {
        return Ok(Check::fail(
            name,
            "no watchdog trip after 150 ms without a host message",
            "the firmware's watchdog is not running: reflash it",
        ));
    };
    probe.send(&HostMessage::ClearFault)?;
    probe.listen(Duration::from_millis(30), keep)?;
    probe.send(&HostMessage::RequestStatus)?;
    let after = probe.listen_until(Duration::from_millis(300), keep, |h| !h.statuses.is_empty())?;
    match after.statuses.last() {
        Some(s) if s.outputs_enabled && s.latched_fault.is_none() => Ok(Check::pass(
            name,
            format!(
                "tripped after {:.0} ms of silence, outputs enabled again after ClearFault",
                f64::from(silent_for_us) / 1e3
            ),
        )),
        Some(s) => Ok(Check::fail(
            name,
            format!(
                "tripped, but after ClearFault: outputs enabled {}, latched {:?}",
                s.outputs_enabled,
                s.latched_fault.map(|f| f.to_string())
            ),
            "the board does not recover from a watchdog trip: reflash it",
        )),
        None => Ok(Check::fail(
            name,
            "tripped, but no status after ClearFault",
            "the firmware does not answer RequestStatus: reflash it",
        )),
    }
}

/// Handshakes on `link` and runs the checks of the board's kind (`expected` refuses another).
pub fn run<L: Link>(
    mut link: L,
    device: &str,
    expected: Option<DeviceKind>,
    sim_faults: Vec<sim::SimFault>,
) -> Result<Report, SelftestError> {
    let connected = connect(&mut link, expected, Duration::from_secs(2))?;
    let hello = connected.hello;
    let mut checks = vec![Check::pass(
        "identity",
        format!(
            "{} rev {}, firmware {}.{}.{}, protocol {}.{}, board {:016x}{}",
            board::handshake::kind_name(hello.kind),
            hello.hardware_revision,
            hello.firmware.major,
            hello.firmware.minor,
            hello.firmware.patch,
            connected.protocol.major,
            connected.protocol.minor,
            hello.device_id,
            if hello.simulated { " (simulated)" } else { "" }
        ),
    )];
    let mut probe = Probe::new(link, &connected.leftover);
    checks.extend(match hello.kind {
        DeviceKind::Omni => omni::run(&mut probe)?,
        DeviceKind::MagPen => magpen::run(&mut probe)?,
    });
    Ok(Report {
        device: device.to_owned(),
        hello: Some(hello),
        protocol: Some(connected.protocol),
        sim_faults,
        checks,
    })
}

/// `haptics selftest`: the report (to print) and the error that sets the exit status.
pub fn run_cli(args: &SelftestArgs) -> Result<Report, SelftestError> {
    let faults = args.sim_faults.clone();
    match args.device.as_str() {
        "sim" | "sim:omni" => {
            let mut config = sim::OmniSimConfig::omni_v2();
            config.seed = args.seed;
            for f in &faults {
                f.apply(&mut config);
            }
            let board = sim::VirtualOmni::new(config)?;
            run(
                SimLink::new(board),
                &args.device,
                Some(DeviceKind::Omni),
                faults,
            )
        }
        other if !faults.is_empty() => Err(SelftestError::FaultWithoutSim(other.to_owned())),
        "sim:magpen" => {
            // Powered up 10 mm and 8 mm away from home, as `haptics magpen --device sim`.
            let stage = firmware::magpen::StageConfig::magpen();
            let board = sim::VirtualMagPen::new(stage, [0.01, 0.008])?;
            run(
                SimLink::new(board),
                &args.device,
                Some(DeviceKind::MagPen),
                faults,
            )
        }
        path => run(SerialLink::open(path)?, path, None, faults),
    }
}

impl Report {
    /// `Ok` when every check passed, else [`SelftestError::Failed`].
    pub fn outcome(&self) -> Result<(), SelftestError> {
        match self.failed() {
            0 => Ok(()),
            failed => Err(SelftestError::Failed {
                failed,
                total: self.checks.len(),
            }),
        }
    }
}
