//! Command-line pieces the subcommands share: the flags of a live run and their checks.

use std::path::PathBuf;

/// `Ok` unless `value` is given and is not a positive, finite number of seconds (the error
/// names `flag`).
pub fn positive_seconds(flag: &str, value: Option<f64>) -> Result<(), String> {
    match value {
        Some(v) if !(v.is_finite() && v > 0.0) => {
            Err(format!("{flag} {v}: must be a positive number of seconds"))
        }
        _ => Ok(()),
    }
}

/// The flags of a live loop (`haptics omni`, `haptics magpen`), flattened into each.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Seed of the simulated user (`--device sim`; MagPen: the first participant, each
    /// stroke takes the next).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seconds between status lines on stderr (0: none).
    #[arg(long, default_value_t = 1.0)]
    pub status_every: f64,
    /// Record every stage to this MCAP file (opens in Foxglove).
    #[arg(long)]
    pub record: Option<PathBuf>,
}

impl RunArgs {
    /// What is wrong with `--duration` or `--status-every`, if anything.
    pub fn check(&self) -> Result<(), String> {
        positive_seconds("--duration", self.duration)?;
        if !(self.status_every.is_finite() && self.status_every >= 0.0) {
            return Err(format!(
                "--status-every {}: must be a number of seconds, 0 for none",
                self.status_every
            ));
        }
        Ok(())
    }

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
