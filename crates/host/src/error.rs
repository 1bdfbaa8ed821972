//! [`HapticsError`]: every way a `haptics` subcommand fails, and the exit code it gives.
//!
//! The exit codes, the same for every binary of the workspace:
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | runtime failure: a file, a port, a board, the bus did not do what was needed |
//! | 2 | usage error: a flag clap rejects, or a flag value the program rejects after parsing |
//! | 3 | safety stop: the board reported a fault, or it was lost or fell silent mid-run; its outputs (coils, magnet) were commanded off |

use std::path::PathBuf;

use board::omni::OmniSessionError;
use board::{LinkError, StageSessionError};

use crate::calibrate::CalibrateError;
use crate::devices::ProbeError;
use crate::digitizer::DigitizerError;
use crate::echo::EchoError;
use crate::magpen::HostError;
use crate::omni::OmniError;
use crate::replay::ReplayError;
use crate::virtual_board::ServeError;

pub use cli_support::ExitKind;

/// What `haptics` says when the bus under `--ipc-root root` cannot be opened: `error`, with
/// the root (which [`haptics_ipc::IpcError::AlreadyPublished`] names already) and what to do.
pub fn ipc_message(root: &str, error: &haptics_ipc::IpcError) -> String {
    match error {
        haptics_ipc::IpcError::AlreadyPublished { .. } => {
            format!("{error} (end that one, or run this one with another --ipc-root, or --no-ipc)")
        }
        _ => format!(
            "IPC (--ipc-root {root}): {error} (another haptics on this root? --no-ipc runs without)"
        ),
    }
}

/// An input file named on the command line that cannot be used (read, parsed or created).
#[derive(Debug, thiserror::Error)]
#[error("{flag} {}: {source}", path.display())]
pub struct FileError {
    /// The flag that names it (`--calibration`, `--record`, …).
    pub flag: &'static str,
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

impl FileError {
    /// `flag path: source`.
    pub fn new(
        flag: &'static str,
        path: impl Into<PathBuf>,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        Self {
            flag,
            path: path.into(),
            source: source.into(),
        }
    }
}

/// Why a `haptics` subcommand failed.
#[derive(Debug, thiserror::Error)]
pub enum HapticsError {
    /// A flag value rejected after parsing (says which and why).
    #[error("{0}")]
    Usage(String),
    /// An input or output file named by a flag.
    #[error(transparent)]
    File(#[from] FileError),
    /// A file refused by the output rules (an output that is an input, an existing output
    /// without `--force`, …: exit 2), or one that could not be read or created (exit 1).
    #[error(transparent)]
    Files(#[from] cli_support::files::FileError),
    /// An output file could not be written to the end: the run was stopped (each entry names
    /// the flag, the error and where the data so far is).
    #[error("the run was stopped: {}", .0.join("; "))]
    OutputFailed(Vec<String>),
    /// `haptics omni`.
    #[error(transparent)]
    Omni(#[from] OmniError),
    /// `haptics magpen` (and a MagPen recording replayed).
    #[error(transparent)]
    MagPen(#[from] HostError),
    /// `haptics calibrate`.
    #[error(transparent)]
    Calibrate(#[from] CalibrateError),
    /// `haptics virtual-board`.
    #[error(transparent)]
    Serve(#[from] ServeError),
    /// `haptics echo`.
    #[error(transparent)]
    Echo(#[from] EchoError),
    /// `haptics digitizer`.
    #[error(transparent)]
    Digitizer(#[from] DigitizerError),
    /// `haptics devices`: the ports named that show no board (each with its reason).
    #[error("{}", .0.iter().map(|(path, e)| match e {
        ProbeError::Open(e) => e.to_string(),
        e => format!("{path}: {e}"),
    }).collect::<Vec<_>>().join("; "))]
    Devices(Vec<(String, ProbeError)>),
    /// A recording that cannot be replayed.
    #[error("{what}: {source}")]
    Replay {
        /// The recording, as the command line named it.
        what: String,
        /// Why not.
        source: ReplayError,
    },
    /// The IPC bus could not be opened, e.g. another host publishes on the root
    /// ([`haptics_ipc::IpcError::AlreadyPublished`]).
    #[error("{}", ipc_message(root, source))]
    Ipc {
        /// The root asked for.
        root: String,
        /// What iceoryx2 said.
        source: haptics_ipc::IpcError,
    },
    /// A serial port that cannot be opened.
    #[error("--device {0}")]
    Open(#[from] board::serial::OpenError),
    /// The virtual Omni could not be built.
    #[error("virtual Omni: {0}")]
    VirtualOmni(#[from] firmware::omni::ConfigError),
    /// The virtual MagPen could not be built.
    #[error("virtual MagPen: {0}")]
    VirtualMagPen(#[from] firmware::magpen::StageConfigError),
    /// The Ctrl-C handler could not be installed.
    #[error("cannot install the Ctrl-C handler: {0}")]
    Signal(#[from] ctrlc::Error),
    /// stdout is gone, or the summary could not be written.
    #[error("cannot write the output: {0}")]
    Output(#[from] std::io::Error),
    /// The summary could not be serialised.
    #[error("the summary: {0}")]
    Json(#[from] serde_json::Error),
    /// `haptics selftest`: it could not run, or checks failed.
    #[error("selftest: {0}")]
    Selftest(#[from] crate::selftest::SelftestError),
}

impl HapticsError {
    /// What the error means for the exit status ([`ExitKind`]).
    #[must_use]
    pub fn kind(&self) -> ExitKind {
        use ExitKind::{Runtime, SafetyStop, Usage};
        match self {
            Self::Usage(_) => Usage,
            Self::Files(e) => e.exit_kind(),
            Self::Omni(OmniError::Lost(..) | OmniError::Fault(..)) => SafetyStop,
            Self::MagPen(e) => match e {
                HostError::Record(crate::record::RecordError::File(e)) if e.is_usage() => Usage,
                HostError::Fault(..) | HostError::Lost(..) => SafetyStop,
                HostError::Session(StageSessionError::Fault(_)) => SafetyStop,
                _ => Runtime,
            },
            Self::Calibrate(e) => match e {
                CalibrateError::Options(_) => Usage,
                CalibrateError::Lost(_) => SafetyStop,
                CalibrateError::Board(
                    OmniSessionError::Fault { .. }
                    | OmniSessionError::Silent { .. }
                    | OmniSessionError::Link(LinkError::Lost { .. }),
                ) => SafetyStop,
                _ => Runtime,
            },
            Self::Serve(ServeError::Options(_)) => Usage,
            Self::Serve(ServeError::Files(e)) if e.is_usage() => Usage,
            Self::Echo(EchoError::UnknownTopic(_)) => Usage,
            Self::Selftest(crate::selftest::SelftestError::FaultWithoutSim(_)) => Usage,
            // The map needs a flag the device cannot stand in for (`--x-range`, `--area`).
            Self::Digitizer(DigitizerError::Map(..)) => Usage,
            _ => Runtime,
        }
    }

    /// The exit code: [`ExitKind::code`] of [`HapticsError::kind`].
    #[must_use]
    pub fn exit_code(&self) -> u8 {
        self.kind().code()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_error_has_its_exit_code() {
        let silent = OmniSessionError::Silent {
            link: "sim".into(),
            silent_ms: 250,
        };
        let lost = HapticsError::from(OmniError::Lost(silent, Box::default()));
        assert_eq!(lost.exit_code(), 3);
        assert!(lost.to_string().contains("went away"), "{lost}");
        // What became of the coils is what the figures say, not a promise.
        assert!(
            lost.to_string().contains("zero currents could not be sent"),
            "{lost}"
        );
        let stats = crate::omni::OmniStats {
            safe_state_commanded: true,
            ..Default::default()
        };
        let silent = OmniSessionError::Silent {
            link: "sim".into(),
            silent_ms: 250,
        };
        let commanded = HapticsError::from(OmniError::Lost(silent, Box::new(stats)));
        assert!(
            commanded
                .to_string()
                .contains("the coils were commanded off"),
            "{commanded}"
        );
        let gone = HostError::Lost("gone".into(), Box::default());
        assert_eq!(HapticsError::from(gone).exit_code(), 3);
        assert_eq!(HapticsError::Usage("--duration -1".into()).exit_code(), 2);
        let open = board::serial::OpenError::NotATty {
            path: "/dev/null".into(),
        };
        assert_eq!(HapticsError::from(open).exit_code(), 1);
        let taken = haptics_ipc::IpcError::AlreadyPublished {
            root: "r".into(),
            topic: "omni/frame",
            other: None,
        };
        let ipc = HapticsError::Ipc {
            root: "r".into(),
            source: taken,
        };
        assert_eq!(ipc.exit_code(), 1);
        assert!(ipc.to_string().contains("\"r\": omni/frame"), "{ipc}");
    }
}
