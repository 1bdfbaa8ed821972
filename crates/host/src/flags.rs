//! Command-line pieces the subcommands share: the flags of a live run and their checks.

use std::path::PathBuf;

/// The flags of a live loop (`haptics omni`, `haptics magpen`), flattened into each.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Seed of the simulated user (`--device sim`; MagPen: the first participant, each
    /// stroke takes the next).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many seconds, at most 30 days (default: run until Ctrl-C).
    #[arg(long, value_parser = cli_support::seconds::positive())]
    pub duration: Option<f64>,
    /// Seconds between status lines on stderr (0: none).
    #[arg(long, default_value_t = 1.0, value_parser = cli_support::seconds::non_negative())]
    pub status_every: f64,
    /// Record every stage to this MCAP file (opens in Foxglove). Written to FILE.partial and
    /// renamed at the end of the run.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Replace existing output files (without it, an existing output is refused; an output
    /// that is also an input is refused in any case).
    #[arg(long)]
    pub force: bool,
}

impl RunArgs {
    /// Seconds between status lines, `None` for none.
    #[must_use]
    pub fn status_interval(&self) -> Option<f64> {
        (self.status_every > 0.0).then_some(self.status_every)
    }
}

/// What a live run gives `main`: the summary (if the loop ran: a fault or a lost board still
/// ends with the figures so far) and the error (if any).
#[derive(Debug, Default)]
pub struct Outcome {
    /// The exit summary as JSON.
    pub summary: Option<serde_json::Value>,
    /// Why the run failed.
    pub error: Option<crate::error::HapticsError>,
}

impl Outcome {
    /// A run that failed before its loop started.
    pub fn failed(error: impl Into<crate::error::HapticsError>) -> Self {
        Self {
            summary: None,
            error: Some(error.into()),
        }
    }
}

/// `Err(HapticsError::Usage)` with the message of a rejected flag value.
pub fn usage<T>(r: Result<T, String>) -> Result<T, crate::error::HapticsError> {
    r.map_err(crate::error::HapticsError::Usage)
}
