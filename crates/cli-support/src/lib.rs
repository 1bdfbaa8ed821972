//! What every binary of the workspace does the same way with its command line, written once:
//!
//! - [`files`]: output files that never destroy inputs. A run declares its inputs and outputs
//!   in a [`files::FilePlan`] and checks it before it opens anything (an output that is the
//!   same file as an input, or that exists without `--force`, is refused); each output is then
//!   written to `NAME.partial` beside it and renamed into place when the run ends
//!   ([`files::OutputFile`]), so a run cut off leaves the previous file intact and its own
//!   partial file readable. Inputs that must be read whole are read with a size limit, and only
//!   from regular files ([`files::read_input`]).
//! - [`seconds`]: every duration flag in `[0, 30 days]`, parsed by one clap value parser.
//! - [`excerpt`]: error messages quote at most a short excerpt of the offending input.
//! - `testing` (feature `testing`, for tests): the same-file property run against a binary's
//!   every input and output flag.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod files;
#[cfg(feature = "clap")]
pub mod seconds;
#[cfg(feature = "testing")]
#[allow(clippy::panic)] // Test support: a failed check is a panic with the command line.
pub mod testing;

use std::borrow::Cow;

/// What an error means for a program's exit status: the codes every binary of the workspace
/// exits with (README, "Exit codes").
///
/// | code | meaning |
/// |---|---|
/// | 0 | success |
/// | 1 | runtime failure: a file, a port, a board, the bus did not do what was needed |
/// | 2 | usage error: a flag clap rejects, or a flag value the program rejects after parsing (an output that would destroy an input, an existing output without `--force`) |
/// | 3 | safety stop: the board reported a fault, or it was lost or fell silent mid-run; its outputs (coils, magnet) were commanded off |
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitKind {
    /// Exit 2.
    Usage,
    /// Exit 1.
    Runtime,
    /// Exit 3.
    SafetyStop,
}

impl ExitKind {
    /// The exit code.
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Self::Runtime => 1,
            Self::Usage => 2,
            Self::SafetyStop => 3,
        }
    }
}

impl files::FileError {
    /// [`ExitKind::Usage`] for a refusal by the output rules, else [`ExitKind::Runtime`].
    #[must_use]
    pub fn exit_kind(&self) -> ExitKind {
        if self.is_usage() {
            ExitKind::Usage
        } else {
            ExitKind::Runtime
        }
    }
}

/// How many characters of an offending input an error message quotes at most.
pub const EXCERPT_CHARS: usize = 40;

/// `text` as an error message quotes it: at most [`EXCERPT_CHARS`] characters, control
/// characters escaped (`\u{0}`, `\n`: nothing from a file reaches a terminal raw), and an
/// ellipsis with the length where it was cut, so that a 50 MB malformed number is not echoed
/// in full.
///
/// ```
/// assert_eq!(cli_support::excerpt("1.5x"), "1.5x");
/// let long = "9".repeat(1000);
/// assert_eq!(cli_support::excerpt(&long), format!("{}… (1000 bytes)", "9".repeat(40)));
/// assert_eq!(cli_support::excerpt("a\0b"), "a\\u{0}b");
/// ```
#[must_use]
pub fn excerpt(text: &str) -> Cow<'_, str> {
    let cut = text.char_indices().nth(EXCERPT_CHARS).map(|(end, _)| end);
    let head = &text[..cut.unwrap_or(text.len())];
    if cut.is_none() && !head.chars().any(char::is_control) {
        return Cow::Borrowed(text);
    }
    let mut out: String = head
        .chars()
        .flat_map(|c| {
            let escaped: Vec<char> = if c.is_control() {
                c.escape_default().collect()
            } else {
                vec![c]
            };
            escaped
        })
        .collect();
    if cut.is_some() {
        out.push_str(&format!("… ({} bytes)", text.len()));
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_excerpt_cuts_on_a_character_boundary() {
        let text = "µ".repeat(100);
        let cut = excerpt(&text);
        assert!(cut.starts_with(&"µ".repeat(EXCERPT_CHARS)));
        assert!(cut.ends_with("… (200 bytes)"));
        assert_eq!(
            excerpt(&"µ".repeat(EXCERPT_CHARS)),
            "µ".repeat(EXCERPT_CHARS)
        );
    }
}
