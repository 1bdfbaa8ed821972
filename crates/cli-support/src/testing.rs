//! The property every binary's tests check (feature `testing`): no output flag, pointed at the
//! file an input flag reads (by the same path, through a symlink, or through a hard link),
//! ever writes it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};

/// How a binary takes an input file.
#[derive(Clone, Copy, Debug)]
pub struct Input<'a> {
    /// The flag (`--frames`), or `""` for a positional argument.
    pub flag: &'a str,
    /// Written before the path in the flag's value (`replay:` for `--device replay:FILE`).
    pub prefix: &'a str,
}

impl<'a> Input<'a> {
    /// `flag FILE`.
    #[must_use]
    pub const fn flag(flag: &'a str) -> Self {
        Self { flag, prefix: "" }
    }
}

/// One binary's command line to check: `bin base… INPUT… OUTPUT…`.
#[derive(Clone, Debug)]
pub struct SameFileCase<'a> {
    /// The binary.
    pub bin: &'a Path,
    /// The arguments before the file flags (a subcommand, flags that make it start).
    pub base: &'a [&'a str],
    /// Every input flag of that command line.
    pub inputs: &'a [Input<'a>],
    /// Every output flag of that command line.
    pub outputs: &'a [&'a str],
}

/// Numbers the files across calls (several cases may share a directory).
static NEXT: AtomicUsize = AtomicUsize::new(0);

const PRECIOUS: &[u8] = b"a participant's recording: must survive\n";

/// Runs every (input, output, way of naming the same file) combination of `case` in `dir`,
/// each also with `--force`, and panics with the command line if one exits other than 2,
/// says nothing of the same file, or changes the input. Returns the number of runs.
pub fn check_same_file_refused(case: &SameFileCase<'_>, dir: &Path) -> usize {
    let mut runs = 0;
    for (k, input) in case.inputs.iter().enumerate() {
        for output in case.outputs {
            for way in ["path", "symlink", "hard link"] {
                for force in [false, true] {
                    let n = NEXT.fetch_add(1, Ordering::Relaxed);
                    let file = dir.join(format!("input-{k}-{n}"));
                    std::fs::write(&file, PRECIOUS).unwrap_or_else(|e| panic!("{e}"));
                    let alias = alias(&file, way);
                    let mut command = Command::new(case.bin);
                    command.args(case.base);
                    let mut value = std::ffi::OsString::from(input.prefix);
                    value.push(&file);
                    if !input.flag.is_empty() {
                        command.arg(input.flag);
                    }
                    command.arg(value).arg(output).arg(&alias);
                    if force {
                        command.arg("--force");
                    }
                    let out = command.output().unwrap_or_else(|e| panic!("{e}"));
                    let stderr = String::from_utf8_lossy(&out.stderr);
                    let shown = format!("{command:?}");
                    assert_eq!(out.status.code(), Some(2), "{shown}: {stderr}");
                    assert!(stderr.contains("same file"), "{shown}: {stderr}");
                    let now = std::fs::read(&file).unwrap_or_default();
                    assert_eq!(now, PRECIOUS, "{shown} changed its input");
                    runs += 1;
                }
            }
        }
    }
    runs
}

fn alias(file: &Path, way: &str) -> PathBuf {
    let alias = file.with_extension(way.replace(' ', "-"));
    match way {
        "symlink" => {
            #[cfg(unix)]
            std::os::unix::fs::symlink(file, &alias).unwrap_or_else(|e| panic!("{e}"));
            alias
        }
        "hard link" => {
            std::fs::hard_link(file, &alias).unwrap_or_else(|e| panic!("{e}"));
            alias
        }
        _ => file.to_path_buf(),
    }
}
