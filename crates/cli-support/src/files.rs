//! Files named on the command line: outputs that never destroy inputs, inputs read with bounds.
//!
//! The rules, the same for every binary of the workspace:
//!
//! 1. **Checked before anything is opened.** A run lists what it reads and writes in a
//!    [`FilePlan`] and calls [`FilePlan::check`] after parsing its flags and before it opens a
//!    board, a port or a file. An output that is the same file as an input (same device and
//!    inode: a symlink or a hard link to an input counts), or as another output, is refused.
//! 2. **An existing output is kept unless `--force`.** Without it, an output that exists as a
//!    regular file (or a non-empty output directory) is refused. Outputs that are not regular
//!    files (`/dev/null`, a FIFO, a terminal) are streams: they are written directly, never
//!    refused for existing, never renamed.
//! 3. **Written beside, renamed at the end.** An [`OutputFile`] writes `NAME.partial` in the
//!    output's directory and renames it to `NAME` on [`OutputFile::commit`] (after `fsync`). A
//!    run killed or failing mid-way leaves the previous `NAME` intact and its own data in
//!    `NAME.partial`, readable; a later run refuses to overwrite that partial file without
//!    `--force`, since it may be the only copy of a cut-off recording.
//! 4. **Inputs read whole are bounded.** [`read_input`] reads only regular files, and only up to
//!    a limit the caller documents (JSON and SVG files: a few MiB); streams use [`open_input`]
//!    (regular files only) and bound their own records.

use std::ffi::OsString;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The flag every binary uses to replace existing outputs.
pub const FORCE_FLAG: &str = "--force";

/// Why a file named on the command line was refused or could not be used. Every message
/// names the flag and the path.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// An output is the same file as an input: writing it would destroy the input.
    #[error(
        "{output_flag} {}: is the same file as {input_flag} {}; writing it would destroy the input",
        output.display(),
        input.display()
    )]
    SameFile {
        /// The output's flag.
        output_flag: String,
        /// The output's path.
        output: PathBuf,
        /// The input's flag.
        input_flag: String,
        /// The input's path.
        input: PathBuf,
    },
    /// Two outputs name the same file.
    #[error("{flag} {}: is also the output of {other_flag}", path.display())]
    TwoOutputs {
        /// The later output's flag.
        flag: String,
        /// Its path.
        path: PathBuf,
        /// The earlier output's flag.
        other_flag: String,
    },
    /// The output exists and `--force` was not given.
    #[error("{flag} {}: exists; pass {FORCE_FLAG} to replace it", path.display())]
    Exists {
        /// The flag.
        flag: String,
        /// The existing output.
        path: PathBuf,
    },
    /// A run that was cut off left its partial file, and `--force` was not given.
    #[error(
        "{flag} {}: {} exists (a run writing it was cut off, and it may be the only copy of its data); move it away or pass {FORCE_FLAG}",
        path.display(),
        partial.display()
    )]
    PartialExists {
        /// The flag.
        flag: String,
        /// The output.
        path: PathBuf,
        /// The partial file in the way.
        partial: PathBuf,
    },
    /// The output's directory does not exist.
    #[error("{flag} {}: the directory {} does not exist", path.display(), dir.display())]
    NoDirectory {
        /// The flag.
        flag: String,
        /// The output.
        path: PathBuf,
        /// Its directory.
        dir: PathBuf,
    },
    /// A file was expected and a directory found.
    #[error("{flag} {}: is a directory", path.display())]
    IsDirectory {
        /// The flag.
        flag: String,
        /// The path.
        path: PathBuf,
    },
    /// An input that must be a regular file is something else (a device, a FIFO, a socket).
    #[error("{flag} {}: is not a regular file ({kind}); give a file", path.display())]
    NotRegular {
        /// The flag.
        flag: String,
        /// The path.
        path: PathBuf,
        /// What it is.
        kind: &'static str,
    },
    /// An input that is read whole is larger than its limit.
    #[error("{flag} {}: {size} bytes is more than the {limit} bytes such a file may have", path.display())]
    TooLarge {
        /// The flag.
        flag: String,
        /// The path.
        path: PathBuf,
        /// Its size (or the bytes read before giving up).
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// The system refused.
    #[error("{flag} {}: cannot {action}: {source}", path.display())]
    Io {
        /// The flag.
        flag: String,
        /// The path.
        path: PathBuf,
        /// What was being done ("create", "write", "read", …).
        action: &'static str,
        /// What the system said.
        source: io::Error,
    },
}

impl FileError {
    /// Whether the command line is at fault (exit status 2): a refusal by the plan's rules
    /// (an output that is an input or another output, an existing output without `--force`),
    /// not a place that cannot be written or a file that cannot be read (exit status 1).
    #[must_use]
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            Self::SameFile { .. }
                | Self::TwoOutputs { .. }
                | Self::Exists { .. }
                | Self::PartialExists { .. }
        )
    }

    fn io(flag: &str, path: &Path, action: &'static str) -> impl FnOnce(io::Error) -> Self {
        let (flag, path) = (flag.to_string(), path.to_path_buf());
        move |source| Self::Io {
            flag,
            path,
            action,
            source,
        }
    }
}

/// `NAME.partial` beside `path`: where an [`OutputFile`] writes until it is committed.
#[must_use]
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map_or_else(OsString::new, OsString::from);
    name.push(".partial");
    path.with_file_name(name)
}

/// The identity of an existing file, following symlinks: two paths with the same identity
/// are the same file.
#[cfg(unix)]
fn identity(meta: &fs::Metadata, _path: &Path) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    (meta.dev(), meta.ino())
}

#[cfg(not(unix))]
fn identity(_meta: &fs::Metadata, path: &Path) -> PathBuf {
    fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
}

/// What a path names, for the rules.
fn kind_of(meta: &fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if meta.is_dir() {
        "a directory"
    } else if meta.is_file() {
        "a regular file"
    } else {
        "not a file"
    }
}

/// The directory an output is created in ("." for a bare file name).
fn directory_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A path made comparable for an output that does not exist yet: its directory resolved.
fn normalised(path: &Path) -> PathBuf {
    let dir = fs::canonicalize(directory_of(path)).unwrap_or_else(|_| directory_of(path));
    path.file_name().map_or(dir.clone(), |name| dir.join(name))
}

#[derive(Debug, Clone)]
struct Named {
    flag: String,
    path: PathBuf,
    directory: bool,
}

/// What a run reads and writes, checked as a whole before anything is opened (the module's
/// rules 1 and 2).
///
/// ```
/// # fn main() -> Result<(), cli_support::files::FileError> {
/// use cli_support::files::FilePlan;
/// use std::path::Path;
/// let dir = std::env::temp_dir().join(format!("plan-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).ok();
/// let frames = dir.join("frames.csv");
/// std::fs::write(&frames, "t\n").ok();
/// let mut plan = FilePlan::new(false);
/// plan.input("--frames", frames.as_path()).output("--out", frames.as_path());
/// let refused = plan.check().unwrap_err();
/// assert!(refused.to_string().contains("is the same file as --frames"));
/// # std::fs::remove_dir_all(&dir).ok();
/// # Ok(()) }
/// ```
#[derive(Debug, Clone, Default)]
pub struct FilePlan {
    inputs: Vec<Named>,
    outputs: Vec<Named>,
    overwrite: bool,
}

impl FilePlan {
    /// An empty plan; `overwrite` is the binary's `--force`.
    #[must_use]
    pub fn new(overwrite: bool) -> Self {
        Self {
            overwrite,
            ..Self::default()
        }
    }

    /// Whether existing outputs may be replaced (`--force`).
    #[must_use]
    pub fn overwrite(&self) -> bool {
        self.overwrite
    }

    /// The run reads `path` (given with `flag`); `None` (a flag not given) adds nothing.
    pub fn input<'p>(&mut self, flag: &str, path: impl Into<Option<&'p Path>>) -> &mut Self {
        if let Some(path) = path.into() {
            self.inputs.push(Named {
                flag: flag.to_string(),
                path: path.to_path_buf(),
                directory: false,
            });
        }
        self
    }

    /// The run writes the file `path` (given with `flag`); `None` adds nothing.
    pub fn output<'p>(&mut self, flag: &str, path: impl Into<Option<&'p Path>>) -> &mut Self {
        if let Some(path) = path.into() {
            self.outputs.push(Named {
                flag: flag.to_string(),
                path: path.to_path_buf(),
                directory: false,
            });
        }
        self
    }

    /// The run writes files into the directory `path` (created if missing): refused if it
    /// exists and is not empty, unless `--force`.
    pub fn output_directory(&mut self, flag: &str, path: &Path) -> &mut Self {
        self.outputs.push(Named {
            flag: flag.to_string(),
            path: path.to_path_buf(),
            directory: true,
        });
        self
    }

    /// Applies the rules: the first output that breaks one is the error.
    pub fn check(&self) -> Result<(), FileError> {
        let inputs: Vec<_> = self
            .inputs
            .iter()
            .filter_map(|i| {
                fs::metadata(&i.path)
                    .ok()
                    .map(|m| (i, identity(&m, &i.path)))
            })
            .collect();
        let mut seen: Vec<(OutputKey<_>, &String)> = Vec::new();
        for out in &self.outputs {
            let meta = match fs::metadata(&out.path) {
                Ok(m) => Some(m),
                Err(e) if e.kind() == io::ErrorKind::NotFound => None,
                Err(e) => return Err(FileError::io(&out.flag, &out.path, "inspect")(e)),
            };
            let id = meta.as_ref().map(|m| identity(m, &out.path));
            if let Some(id) = &id
                && let Some((input, _)) = inputs.iter().find(|(_, i)| i == id)
            {
                return Err(FileError::SameFile {
                    output_flag: out.flag.clone(),
                    output: out.path.clone(),
                    input_flag: input.flag.clone(),
                    input: input.path.clone(),
                });
            }
            let key = match id {
                Some(id) => OutputKey::Existing(id),
                None => OutputKey::New(normalised(&out.path)),
            };
            if let Some((_, other)) = seen.iter().find(|(k, _)| *k == key) {
                return Err(FileError::TwoOutputs {
                    flag: out.flag.clone(),
                    path: out.path.clone(),
                    other_flag: (*other).clone(),
                });
            }
            seen.push((key, &out.flag));
            self.check_output(out, meta.as_ref())?;
        }
        Ok(())
    }

    /// Rule 2 and the output's directory, for one output.
    fn check_output(&self, out: &Named, meta: Option<&fs::Metadata>) -> Result<(), FileError> {
        let refuse = || FileError::Exists {
            flag: out.flag.clone(),
            path: out.path.clone(),
        };
        match meta {
            Some(m) if m.is_dir() => {
                if !out.directory {
                    return Err(FileError::IsDirectory {
                        flag: out.flag.clone(),
                        path: out.path.clone(),
                    });
                }
                let mut entries =
                    fs::read_dir(&out.path).map_err(FileError::io(&out.flag, &out.path, "list"))?;
                if !self.overwrite && entries.next().is_some() {
                    return Err(refuse());
                }
                Ok(())
            }
            Some(m) if m.is_file() => {
                if out.directory {
                    return Err(FileError::NotRegular {
                        flag: out.flag.clone(),
                        path: out.path.clone(),
                        kind: "a file, where a directory is wanted",
                    });
                }
                if !self.overwrite {
                    return Err(refuse());
                }
                self.check_partial(out)
            }
            // A stream (/dev/null, a FIFO, a terminal): written directly.
            Some(_) => Ok(()),
            None => {
                let dir = directory_of(&out.path);
                if !out.directory && !dir.is_dir() {
                    return Err(FileError::NoDirectory {
                        flag: out.flag.clone(),
                        path: out.path.clone(),
                        dir,
                    });
                }
                if out.directory {
                    Ok(())
                } else {
                    self.check_partial(out)
                }
            }
        }
    }

    fn check_partial(&self, out: &Named) -> Result<(), FileError> {
        let partial = partial_path(&out.path);
        if !self.overwrite && fs::symlink_metadata(&partial).is_ok() {
            return Err(FileError::PartialExists {
                flag: out.flag.clone(),
                path: out.path.clone(),
                partial,
            });
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum OutputKey<I> {
    Existing(I),
    New(PathBuf),
}

/// An output being written: `NAME.partial` until [`commit`](Self::commit) renames it to
/// `NAME` (the module's rule 3). Dropped without a commit (a run that failed mid-way), the
/// partial file stays, with what was written.
#[derive(Debug)]
pub struct OutputFile {
    flag: String,
    path: PathBuf,
    partial: Option<PathBuf>,
    file: File,
    overwrite: bool,
}

impl OutputFile {
    /// Creates the partial file of `path` (or opens `path` itself if it is a stream such as
    /// `/dev/null` or a FIFO). Checks rule 2 again, since time passed since the plan's check.
    pub fn create(flag: &str, path: &Path, overwrite: bool) -> Result<Self, FileError> {
        // Through a symlink, the file it points to is replaced, not the link.
        let path = match fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => fs::canonicalize(path).unwrap_or(path.into()),
            _ => path.to_path_buf(),
        };
        match fs::metadata(&path) {
            Ok(m) if m.is_dir() => {
                return Err(FileError::IsDirectory {
                    flag: flag.into(),
                    path,
                });
            }
            Ok(m) if !m.is_file() => {
                let file = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(FileError::io(flag, &path, "open"))?;
                return Ok(Self {
                    flag: flag.into(),
                    path,
                    partial: None,
                    file,
                    overwrite,
                });
            }
            Ok(_) if !overwrite => {
                return Err(FileError::Exists {
                    flag: flag.into(),
                    path,
                });
            }
            _ => {}
        }
        let partial = partial_path(&path);
        let mut options = OpenOptions::new();
        options.write(true);
        if overwrite {
            options.create(true).truncate(true);
        } else {
            options.create_new(true);
        }
        let file = options.open(&partial).map_err(|e| {
            if e.kind() == io::ErrorKind::AlreadyExists {
                FileError::PartialExists {
                    flag: flag.into(),
                    path: path.clone(),
                    partial: partial.clone(),
                }
            } else {
                FileError::io(flag, &partial, "create")(e)
            }
        })?;
        Ok(Self {
            flag: flag.into(),
            path,
            partial: Some(partial),
            file,
            overwrite,
        })
    }

    /// The output's final path.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the data is until the commit (`None` for a stream, written in place).
    #[must_use]
    pub fn partial(&self) -> Option<&Path> {
        self.partial.as_deref()
    }

    /// The flag that named the output.
    #[must_use]
    pub fn flag(&self) -> &str {
        &self.flag
    }

    /// Flushes the data to the disk and renames the partial file to the output's name. Without
    /// `--force`, a file that appeared at that name meanwhile is not replaced (the error says
    /// so; the data stays in the partial file).
    pub fn commit(mut self) -> Result<(), FileError> {
        self.file
            .flush()
            .map_err(FileError::io(&self.flag, &self.path, "write"))?;
        let Some(partial) = self.partial.take() else {
            return Ok(());
        };
        self.file
            .sync_all()
            .map_err(FileError::io(&self.flag, &partial, "write"))?;
        if self.overwrite {
            fs::rename(&partial, &self.path).map_err(FileError::io(
                &self.flag,
                &self.path,
                "rename the partial file to",
            ))?;
        } else {
            // A hard link fails if the name exists: no window in which another file is
            // replaced. File systems without hard links fall back to a checked rename.
            match fs::hard_link(&partial, &self.path) {
                Ok(()) => fs::remove_file(&partial)
                    .map_err(FileError::io(&self.flag, &partial, "remove"))?,
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                    return Err(FileError::Exists {
                        flag: self.flag.clone(),
                        path: self.path.clone(),
                    });
                }
                Err(_) if self.path.exists() => {
                    return Err(FileError::Exists {
                        flag: self.flag.clone(),
                        path: self.path.clone(),
                    });
                }
                Err(_) => fs::rename(&partial, &self.path).map_err(FileError::io(
                    &self.flag,
                    &self.path,
                    "rename the partial file to",
                ))?,
            }
        }
        // The rename itself to the disk (best effort: not every system opens directories).
        if let Ok(dir) = File::open(directory_of(&self.path)) {
            let _ = dir.sync_all();
        }
        Ok(())
    }

    /// Removes the partial file: for a run that failed before it wrote anything worth keeping
    /// (its start-up). A stream is left alone.
    pub fn discard(mut self) {
        if let Some(partial) = self.partial.take() {
            let _ = fs::remove_file(partial);
        }
    }
}

/// Seeking is the file's (writers such as MCAP's go back to patch their header).
impl Seek for OutputFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.file.seek(pos)
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

/// Writes `bytes` to the output `path` under the module's rules (partial file, rename).
pub fn write_output(
    flag: &str,
    path: &Path,
    overwrite: bool,
    bytes: &[u8],
) -> Result<(), FileError> {
    let mut out = OutputFile::create(flag, path, overwrite)?;
    out.write_all(bytes)
        .map_err(FileError::io(flag, out.partial().unwrap_or(path), "write"))?;
    out.commit()
}

/// Opens the input `path`, refusing anything but a regular file (symlinks followed): a
/// device such as `/dev/zero` would be read forever.
pub fn open_input(flag: &str, path: &Path) -> Result<File, FileError> {
    let regular = |meta: &fs::Metadata| {
        if meta.is_dir() {
            Err(FileError::IsDirectory {
                flag: flag.into(),
                path: path.into(),
            })
        } else if meta.is_file() {
            Ok(())
        } else {
            Err(FileError::NotRegular {
                flag: flag.into(),
                path: path.into(),
                kind: kind_of(meta),
            })
        }
    };
    // Checked before opening (opening a FIFO waits for a writer), and again on the file opened
    // (the path may have changed in between).
    regular(&fs::metadata(path).map_err(FileError::io(flag, path, "read"))?)?;
    let file = File::open(path).map_err(FileError::io(flag, path, "read"))?;
    regular(&file.metadata().map_err(FileError::io(flag, path, "read"))?)?;
    Ok(file)
}

/// The bytes of the input `path`: a regular file of at most `limit` bytes.
pub fn read_input(flag: &str, path: &Path, limit: u64) -> Result<Vec<u8>, FileError> {
    let file = open_input(flag, path)?;
    let too_large = |size| FileError::TooLarge {
        flag: flag.into(),
        path: path.into(),
        size,
        limit,
    };
    let size = file.metadata().map_or(0, |m| m.len());
    if size > limit {
        return Err(too_large(size));
    }
    // The file may grow while it is read: read one byte past the limit at most.
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(FileError::io(flag, path, "read"))?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// The text of the input `path`: a regular UTF-8 file of at most `limit` bytes.
pub fn read_input_to_string(flag: &str, path: &Path, limit: u64) -> Result<String, FileError> {
    let bytes = read_input(flag, path, limit)?;
    String::from_utf8(bytes).map_err(|e| {
        FileError::io(flag, path, "read")(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        ))
    })
}
