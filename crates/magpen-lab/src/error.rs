//! [`LabError`]: why `magpen-eval` or `magpen-experiments` could not finish. Bad flags are
//! clap's (exit 2); these are runtime failures (exit 1), each naming what went wrong and where.

use std::path::PathBuf;

use mpcc::path::PathError;

use crate::eval::EvalError;

/// Why a run of the lab's programs failed.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// The reference file could not be read or parsed.
    #[error("--path {file}: {source}", file = file.display())]
    Reference {
        /// The file as given.
        file: PathBuf,
        /// What was wrong with it.
        source: PathError,
    },
    /// A run could not be made; `what` names it (shape / controller / user / seed).
    #[error("{what}: {source}")]
    Run {
        /// Which run.
        what: String,
        /// Why.
        source: EvalError,
    },
    /// An output could not be written.
    #[error("{file}: cannot write: {source}", file = file.display())]
    Write {
        /// The output file.
        file: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The JSON report could not be formed.
    #[error("cannot form the JSON report: {0}")]
    Json(#[from] serde_json::Error),
}

impl LabError {
    /// A [`LabError::Write`] for `file`.
    pub fn write(file: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let file = file.into();
        move |source| Self::Write { file, source }
    }
}

/// The exit codes of every program of this workspace (README, "Exit codes").
pub mod exit {
    /// A runtime failure (a file that cannot be read, a run that failed).
    pub const FAILURE: u8 = 1;
    /// A usage error (bad flags; clap exits with it too).
    pub const USAGE: u8 = 2;
}
