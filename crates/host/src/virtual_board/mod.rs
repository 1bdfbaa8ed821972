//! `haptics virtual-board`: a virtual board served on a pseudo-terminal, so that any host —
//! `haptics omni --device /dev/pts/N`, or a user's own program — talks to it exactly as to a
//! Teensy on `/dev/ttyACM0`.
//!
//! [`serve`] creates a pty pair, reports the slave's path (the port hosts open), optionally
//! links `--link PATH` to it, and runs the board in real time: every 1 ms control period the
//! board is advanced ([`sim::Pacer`]), what it sent is written to the pty master, and what
//! hosts wrote is fed to the board. The board process keeps its own slave descriptor open,
//! so hosts may come and go as with a real board (which keeps running, and streaming, when
//! its host closes the port).
//!
//! Options for tests of hosts:
//! * `--truth FILE.csv`: for every `OmniFrame` the board emits (decoded from its own outgoing
//!   bytes) one row `frame_seq,device_time_us,x_m,y_m,z_m,ux,uy,uz,i0_a,i1_a,i2_a` — the
//!   tool's true position and axis and the true coil currents. They are sampled at the end of
//!   the 1 ms control period in which the frame was emitted, so they lag the frame's
//!   timestamp by at most one control period (1 ms: 0.1 mm at the hand's 0.1 m/s).
//! * `--garbage-every N`: after every N-th frame, a burst of 4–43 random non-zero bytes and a
//!   `0x00`: one corrupt frame on the host's side. `--garbage-for S` injects only during the
//!   first S seconds (so that a test's host has read all of it before it stops).
//! * `--vanish-after S`: after S seconds the board closes the pty (the device unplugged)
//!   and removes `--link`; hosts see a hang-up.
//! * `--protocol MAJOR.MINOR`: every frame the board sends is relabelled with this protocol
//!   version (hello included), as a board with other firmware would send it. The board still
//!   understands this build's commands; this is for testing a host's refusal.
//!
//! At exit the board prints `{"garbage_frames": n, ...}` ([`ServeReport::to_json`]) on
//! stderr.
//!
//! `haptics virtual-board magpen` serves the virtual MagPen with simulated participants
//! drawing `--shape`/`--path`; their pen reaches hosts through a virtual tablet, a FIFO of
//! evdev records (`--tablet PATH`): see [`magpen`].

use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Args;
use protocol::{DELIMITER, DeviceMessage, MAX_FRAME_LEN, Message, ProtocolVersion, StreamDecoder};
use serialport::{SerialPort, TTYPort};
use sim::{Pacer, VirtualDevice, VirtualOmni};

use board::VirtualBoard;

pub mod magpen;

/// Which virtual board to serve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoardKind {
    /// The virtual Omni-v2 with a simulated hand moving the tool (`host::omni::virtual_omni`).
    Omni,
    /// The virtual MagPen with simulated participants and a virtual tablet ([`magpen`]).
    MagPen,
}

impl std::str::FromStr for BoardKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "omni" => Ok(Self::Omni),
            "magpen" => Ok(Self::MagPen),
            _ => Err(format!("{s}: unknown board (omni, magpen)")),
        }
    }
}

/// `haptics virtual-board` flags.
#[derive(Args, Debug, Clone)]
pub struct VirtualBoardArgs {
    /// The board to serve: omni or magpen.
    pub kind: BoardKind,
    /// Also make this path a symlink to the pty (replaced if it is a symlink already).
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Write the ground truth of every frame the board emits to this CSV file (FILE.partial
    /// until the board stops).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Replace an existing `--truth` file.
    #[arg(long)]
    pub force: bool,
    /// Stop after this many seconds, at most 30 days (default: until Ctrl-C).
    #[arg(long, value_parser = cli_support::seconds::positive())]
    pub duration: Option<f64>,
    /// Seed of the board's noise and its simulated user.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// After every N-th frame, inject one corrupt frame (random bytes).
    #[arg(long, value_name = "N")]
    pub garbage_every: Option<u32>,
    /// Inject garbage only during the first S seconds.
    #[arg(long, value_name = "S", value_parser = cli_support::seconds::positive())]
    pub garbage_for: Option<f64>,
    /// Close the pty after S seconds (the device vanishing) and exit.
    #[arg(long, value_name = "S", value_parser = cli_support::seconds::positive())]
    pub vanish_after: Option<f64>,
    /// Label every frame with this protocol version (a board with other firmware).
    #[arg(long, value_name = "MAJOR.MINOR", value_parser = parse_version)]
    pub protocol: Option<ProtocolVersion>,
    /// MagPen: write the participants' pen to this FIFO as evdev records (created if missing),
    /// for `haptics magpen --tablet PATH --x-range 0,20000 --y-range 0,15000 --area 200,150`.
    #[arg(long)]
    pub tablet: Option<PathBuf>,
    /// MagPen: the shape the participants draw (circle, line, spiral, sinus, ellipse, dog).
    #[arg(long, conflicts_with = "path")]
    pub shape: Option<mpcc::path::Shape>,
    /// MagPen: the path the participants draw, a CSV (x,y in m) or an SVG file (1 mm per unit,
    /// centred on the stage).
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// MagPen: the participants' profile: steady | variable | pausing | deviating.
    #[arg(long, default_value = "steady")]
    pub user: sim::UserProfile,
}

/// `1.0` → version 1.0.
pub fn parse_version(s: &str) -> Result<ProtocolVersion, String> {
    let bad = || format!("{s}: expected MAJOR.MINOR, e.g. 2.0");
    let (major, minor) = s.split_once('.').ok_or_else(bad)?;
    Ok(ProtocolVersion {
        major: major.trim().parse().map_err(|_| bad())?,
        minor: minor.trim().parse().map_err(|_| bad())?,
    })
}

/// What the board did, for the report at exit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ServeReport {
    /// The pty the board was served on.
    pub path: String,
    /// Sensor frames the board emitted.
    pub frames: u64,
    /// Corrupt frames injected (`--garbage-every`).
    pub garbage_frames: u64,
    /// Bytes hosts sent.
    pub host_bytes: u64,
    /// Bytes written to the pty.
    pub board_bytes: u64,
    /// Bytes dropped because no host read them (more than 64 KiB queued).
    pub dropped_bytes: u64,
    /// True if `--vanish-after` closed the pty.
    pub vanished: bool,
    /// Simulated time the pacer dropped because this process fell behind (µs).
    pub dropped_sim_time_us: u64,
    /// What the board adds ([`Served::report`]), e.g. the MagPen's strokes.
    pub board: Option<serde_json::Value>,
}

impl ServeReport {
    /// The report as printed on stderr at exit.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "garbage_frames": self.garbage_frames,
            "frames": self.frames,
            "host_bytes": self.host_bytes,
            "board_bytes": self.board_bytes,
            "dropped_bytes": self.dropped_bytes,
            "vanished": self.vanished,
            "dropped_sim_time_us": self.dropped_sim_time_us,
            "path": self.path,
            "board": self.board,
        })
    }
}

/// Why the board could not be served.
#[derive(Debug)]
pub enum ServeError {
    /// A flag is out of range.
    Options(String),
    /// The board could not be built.
    Board(String),
    /// `--path` cannot be read.
    Path(crate::error::FileError),
    /// No pseudo-terminal could be created.
    Pty(String),
    /// `--link` could not be created.
    Link {
        /// The path asked for.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
    /// `--tablet` could not be created or written.
    Tablet {
        /// The FIFO.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
    /// `--truth` refused by the output rules, or not created.
    Files(cli_support::files::FileError),
    /// `--truth` could not be written.
    Truth {
        /// The file.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
}

impl fmt::Display for ServeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Options(e) => f.write_str(e),
            Self::Board(e) => write!(f, "cannot build the board: {e}"),
            Self::Path(e) => write!(f, "{e}"),
            Self::Pty(e) => write!(f, "cannot create a pseudo-terminal: {e}"),
            Self::Link { path, reason } => write!(f, "--link {}: {reason}", path.display()),
            Self::Tablet { path, reason } => write!(f, "--tablet {}: {reason}", path.display()),
            Self::Truth { path, reason } => write!(f, "--truth {}: {reason}", path.display()),
            Self::Files(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ServeError {}

/// A board that can be served: the virtual device plus how to write its ground truth.
pub trait Served: VirtualBoard {
    /// The truth CSV's header line (no newline).
    fn truth_header(&self) -> &'static str;
    /// The truth row (no newline) for a message the board just emitted, if it is a sensor
    /// frame.
    fn truth_row(&mut self, message: &DeviceMessage) -> Option<String>;
    /// The first error of the board's own outputs (a tablet), which ends the serving.
    fn take_error(&mut self) -> Option<ServeError> {
        None
    }
    /// What the board adds to the exit report.
    fn report(&self) -> Option<serde_json::Value> {
        None
    }
}

impl Served for VirtualOmni {
    fn truth_header(&self) -> &'static str {
        "frame_seq,device_time_us,x_m,y_m,z_m,ux,uy,uz,i0_a,i1_a,i2_a"
    }

    fn truth_row(&mut self, message: &DeviceMessage) -> Option<String> {
        let DeviceMessage::OmniFrame(frame) = message else {
            return None;
        };
        let t = self.truth();
        let (p, u) = t.tool;
        let [i0, i1, i2] = t.currents;
        Some(format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            frame.seq, frame.timestamp_us, p.x, p.y, p.z, u.x, u.y, u.z, i0, i1, i2
        ))
    }
}

/// Parses the flags and serves the board until `stop`, `--duration` or `--vanish-after`;
/// `ready` gets the pty's path once hosts can open it.
pub fn run_cli(
    args: &VirtualBoardArgs,
    stop: &AtomicBool,
    ready: &mut dyn FnMut(&str),
) -> Result<ServeReport, ServeError> {
    cli_support::files::FilePlan::new(args.force)
        .input("--link", args.link.as_deref())
        .output("--truth", args.truth.as_deref())
        .check()
        .map_err(ServeError::Files)?;
    if args.garbage_every == Some(0) {
        return Err(ServeError::Options(
            "--garbage-every 0: must be at least 1 (a corrupt frame after every N-th frame)".into(),
        ));
    }
    let magpen_only = [
        ("--tablet", args.tablet.is_some()),
        ("--shape", args.shape.is_some()),
        ("--path", args.path.is_some()),
    ];
    match args.kind {
        BoardKind::Omni => {
            if let Some((flag, _)) = magpen_only.iter().find(|(_, given)| *given) {
                return Err(ServeError::Options(format!(
                    "{flag} is for the MagPen (`haptics virtual-board magpen`)"
                )));
            }
            let board = crate::omni::virtual_omni(args.seed)
                .map_err(|e| ServeError::Board(format!("virtual Omni: {e}")))?;
            serve(board, args, stop, ready)
        }
        BoardKind::MagPen => {
            let reference = crate::magpen::reference(args.path.as_deref(), 1e-3, args.shape)
                .map_err(ServeError::Path)?;
            let board = magpen::ServedMagPen::new(
                &reference,
                args.user,
                args.seed,
                args.tablet.as_deref(),
            )?;
            serve(board, args, stop, ready)
        }
    }
}

/// Bytes queued for the pty beyond which the oldest frames are dropped (no host reading).
const MAX_QUEUED: usize = 64 * 1024;

/// The board's outgoing stream: decoded (truth, relabelling), garbage added, queued.
struct Outgoing {
    decoder: StreamDecoder<DeviceMessage>,
    /// Bytes of the frame being received from the board.
    frame: Vec<u8>,
    /// Bytes waiting to be written to the pty.
    queue: Vec<u8>,
    frames: u64,
    garbage_every: Option<u32>,
    garbage_until: Option<Instant>,
    garbage_frames: u64,
    rng: u64,
    protocol: Option<ProtocolVersion>,
    truth: Option<(PathBuf, std::io::BufWriter<cli_support::files::OutputFile>)>,
    error: Option<ServeError>,
    dropped_bytes: u64,
}

impl Outgoing {
    fn take<B: Served>(&mut self, bytes: &[u8], board: &mut B) {
        for &b in bytes {
            if b != DELIMITER {
                // An overlong run is reported once; its bytes are still forwarded as they are.
                let _ = self.decoder.push(b);
                self.frame.push(b);
                if self.frame.len() > 4 * MAX_FRAME_LEN {
                    self.queue.append(&mut self.frame);
                }
                continue;
            }
            let decoded = self.decoder.push(b);
            self.frame.push(b);
            match decoded {
                Some(Ok(message)) => self.forward(message, board),
                _ => self.queue.append(&mut self.frame),
            }
            self.frame.clear();
        }
        if self.queue.len() > MAX_QUEUED {
            // No host reads: drop whole frames from the front, down to half the limit.
            let cut = self.queue.len() - MAX_QUEUED / 2;
            let end = self
                .queue
                .iter()
                .skip(cut)
                .position(|&b| b == DELIMITER)
                .map_or(self.queue.len(), |i| cut + i + 1);
            self.queue.drain(..end);
            self.dropped_bytes += end as u64;
        }
    }

    fn forward<B: Served>(&mut self, message: DeviceMessage, board: &mut B) {
        match self.protocol {
            Some(version) => {
                let relabelled = match message {
                    DeviceMessage::Hello(mut h) => {
                        h.protocol = version;
                        DeviceMessage::Hello(h)
                    }
                    other => other,
                };
                if !push_with_version(&relabelled, version, &mut self.queue) {
                    self.queue.extend_from_slice(&self.frame);
                }
            }
            None => self.queue.extend_from_slice(&self.frame),
        }
        if !matches!(
            message,
            DeviceMessage::OmniFrame(_) | DeviceMessage::MagPenFrame(_)
        ) {
            return;
        }
        self.frames += 1;
        if let Some((path, file)) = self.truth.as_mut()
            && let Some(row) = board.truth_row(&message)
            && let Err(e) = writeln!(file, "{row}")
            && self.error.is_none()
        {
            self.error = Some(ServeError::Truth {
                path: path.clone(),
                reason: e.to_string(),
            });
        }
        let due = self
            .garbage_every
            .is_some_and(|n| self.frames.is_multiple_of(u64::from(n)));
        let open = self.garbage_until.is_none_or(|t| Instant::now() < t);
        if due && open {
            let len = 4 + self.next() % 40;
            for _ in 0..len {
                // Non-zero bytes: the burst is one frame, ended by the delimiter below.
                let byte = (self.next() % 255 + 1) as u8;
                self.queue.push(byte);
            }
            self.queue.push(DELIMITER);
            self.garbage_frames += 1;
        }
    }

    /// splitmix64.
    fn next(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

/// The board advanced one control period at a time, its output taken after each: what the
/// pacer drives.
struct Stepped<'a, B> {
    board: &'a mut B,
    out: &'a mut Outgoing,
    scratch: &'a mut Vec<u8>,
}

/// The control period the board is stepped in (µs): truth rows lag by at most this.
const STEP_US: u64 = 1_000;

impl<B: Served> VirtualDevice for Stepped<'_, B> {
    fn now_us(&self) -> u64 {
        self.board.now_us()
    }

    fn advance(&mut self, duration_us: u64) {
        let mut left = duration_us;
        while left > 0 {
            let step = left.min(STEP_US);
            self.board.advance(step);
            left -= step;
            self.scratch.clear();
            self.board.read_bytes(self.scratch);
            self.out.take(self.scratch, self.board);
        }
    }
}

/// Removes `path` if it is a symlink (never a file or directory).
fn remove_symlink(path: &Path) -> Result<(), String> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => {
            std::fs::remove_file(path).map_err(|e| format!("cannot replace the symlink: {e}"))
        }
        Ok(_) => Err("exists and is not a symlink: not replacing it".into()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

/// A pty read or write that moved nothing this time (try again next period).
fn nothing_yet(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::Interrupted
    )
}

/// Serves `board` on a new pty until `stop`, `--duration` or `--vanish-after`.
pub fn serve<B: Served>(
    mut board: B,
    args: &VirtualBoardArgs,
    stop: &AtomicBool,
    ready: &mut dyn FnMut(&str),
) -> Result<ServeReport, ServeError> {
    let (mut master, slave) = TTYPort::pair().map_err(|e| ServeError::Pty(e.to_string()))?;
    let path = slave
        .name()
        .ok_or_else(|| ServeError::Pty("the pty has no name".into()))?;
    let truth = match &args.truth {
        Some(file) => {
            let mut w = cli_support::files::OutputFile::create("--truth", file, args.force)
                .map(std::io::BufWriter::new)
                .map_err(ServeError::Files)?;
            writeln!(w, "{}", board.truth_header()).map_err(|e| ServeError::Truth {
                path: file.clone(),
                reason: e.to_string(),
            })?;
            Some((file.clone(), w))
        }
        None => None,
    };
    if let Some(link) = &args.link {
        let err = |reason: String| ServeError::Link {
            path: link.clone(),
            reason,
        };
        remove_symlink(link).map_err(err)?;
        std::os::unix::fs::symlink(&path, link).map_err(|e| err(e.to_string()))?;
    }

    let start = Instant::now();
    let seconds = |s: f64| start + cli_support::seconds::duration(s);
    let end = args.duration.map(seconds);
    let vanish = args.vanish_after.map(seconds);
    let mut out = Outgoing {
        decoder: StreamDecoder::new(),
        frame: Vec::with_capacity(MAX_FRAME_LEN),
        queue: Vec::new(),
        frames: 0,
        garbage_every: args.garbage_every,
        garbage_until: args.garbage_for.map(seconds),
        garbage_frames: 0,
        rng: args.seed ^ 0x6761_7262_6167_6521,
        protocol: args.protocol,
        truth,
        error: None,
        dropped_bytes: 0,
    };
    let mut report = ServeReport {
        path: path.clone(),
        ..ServeReport::default()
    };
    ready(&path);

    let mut pacer = Pacer::new();
    let mut buf = vec![0u8; 4096];
    let mut scratch = Vec::new();
    let result = loop {
        let now = Instant::now();
        if stop.load(Ordering::Relaxed) || end.is_some_and(|t| now >= t) {
            break Ok(());
        }
        // Vanishing: the board runs up to that moment (what it sent is written), then goes.
        let vanishing = vanish.is_some_and(|t| now >= t);
        pacer.catch_up(&mut Stepped {
            board: &mut board,
            out: &mut out,
            scratch: &mut scratch,
        });
        if let Some(e) = out.error.take().or_else(|| board.take_error()) {
            break Err(e);
        }
        // Write what the pty takes now; the rest waits for the next period.
        if !out.queue.is_empty() {
            let _ = master.set_timeout(Duration::ZERO);
            match master.write(&out.queue) {
                Ok(n) => {
                    out.queue.drain(..n);
                    report.board_bytes += n as u64;
                }
                Err(e) if nothing_yet(&e) => {}
                Err(e) => break Err(ServeError::Pty(format!("writing to the pty: {e}"))),
            }
        }
        if vanishing {
            report.vanished = true;
            break Ok(());
        }
        // Host bytes, waiting at most until the next control period.
        let _ = master.set_timeout(pacer.until_next().min(Duration::from_millis(5)));
        match master.read(&mut buf) {
            Ok(n) => {
                let bytes = buf.get(..n).unwrap_or_default();
                board.write_bytes(bytes);
                report.host_bytes += n as u64;
            }
            Err(e) if nothing_yet(&e) => {}
            Err(e) => break Err(ServeError::Pty(format!("reading from the pty: {e}"))),
        }
    };
    // Closing both ends is the unplug: hosts get a hang-up at once.
    drop(master);
    drop(slave);
    if let Some(link) = &args.link
        && std::fs::read_link(link).is_ok_and(|t| t == Path::new(&path))
    {
        let _ = std::fs::remove_file(link);
    }
    if let Some((file, w)) = out.truth.take() {
        // Renamed into place only when every row was written (else it stays FILE.partial).
        let written = match (&out.error, w.into_inner()) {
            (Some(_), _) => Ok(()),
            (None, Ok(w)) => w.commit().map_err(ServeError::Files),
            (None, Err(e)) => Err(ServeError::Truth {
                path: file,
                reason: e.error().to_string(),
            }),
        };
        written?;
    }
    report.frames = out.frames;
    report.garbage_frames = out.garbage_frames;
    report.dropped_bytes = out.dropped_bytes;
    report.dropped_sim_time_us = pacer.dropped_us();
    report.board = board.report();
    result.map(|()| report)
}

/// Appends `message` as one wire frame of protocol `version` ([`protocol::encode_with_version`]);
/// false (nothing appended) if it cannot be encoded.
fn push_with_version<M: Message>(message: &M, version: ProtocolVersion, out: &mut Vec<u8>) -> bool {
    let mut buf = [0u8; MAX_FRAME_LEN];
    match protocol::encode_with_version(message, version, &mut buf) {
        Ok(frame) => {
            out.extend_from_slice(frame);
            true
        }
        Err(_) => false,
    }
}
