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
    /// An output refused by the output rules (exit 2), or not written (exit 1).
    #[error(transparent)]
    Files(#[from] cli_support::files::FileError),
}

impl LabError {
    /// A [`LabError::Write`] for `file`.
    pub fn write(file: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let file = file.into();
        move |source| Self::Write { file, source }
    }
}

impl LabError {
    /// The exit status it gives (the workspace's codes, `cli_support::ExitKind`).
    #[must_use]
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Files(e) => e.exit_kind(),
            _ => cli_support::ExitKind::Runtime,
        }
        .code()
    }
}
