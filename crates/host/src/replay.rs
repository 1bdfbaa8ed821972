//! A recording standing in for a board (`--device replay:FILE.mcap`): the sensor frames of an
//! Omni recording (`/omni/frame`, written by `haptics omni --record`) played back over a
//! [`Link`], so the live loop re-runs tracking and control on them exactly as it ran live.
//!
//! The replayed board answers the handshake (a simulated Omni), acknowledges the
//! configuration, reports a clean status, and ignores coil commands (it counts them). Frames
//! come at their recorded pace ([`Pace::Recorded`], from their device timestamps) or one per
//! `receive` ([`Pace::Max`]: as fast as the loop takes them, every frame answered). After the
//! last frame the link reports [`LinkError::Ended`], which ends the loop cleanly.
//!
//! A recording is read as it plays, never whole: [`Track`] reads the topic through once
//! (checking every message, counting them, finding where a damaged file stops), then
//! [`Track::messages`] reads it again message by message for the replay. The file is read
//! [`READ_SIZE`] bytes at a time into mcap's I/O-free reader ([`MessageReader`], a
//! [`mcap::sans_io::LinearReader`] with the checks of `MessageStream`), which decompresses one
//! chunk at a time and checks its CRC before giving its messages; no record or chunk larger
//! than [`MAX_RECORD_LEN`] is accepted. Memory stays flat in the length of the recording
//! (about two chunks, each under 1 MiB in a recording of `haptics --record`), and only regular
//! files are read ([`ReplayError::NotAFile`]: `/dev/zero`, a FIFO or a directory never end).

use std::fmt;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mcap::McapError;
use mcap::sans_io::{LinearReaderOptions, MessageReadEvent, MessageReader};
use protocol::device::{
    CoilSample, DeviceHello, DeviceKind, LoopBudget, OmniFrame, OverflowFlags, Status,
};
use protocol::{Config, DeviceMessage, HostMessage, MagRange, PROTOCOL_VERSION, StreamDecoder};

use board::{Link, LinkError};

/// The largest record a replay reads, and the largest chunk (compressed or decompressed):
/// 32 MiB. `haptics omni|magpen --record` closes a chunk every 500 ms or at 1 MiB (mcap's
/// default chunk size), whichever comes first (an Omni chunk is about 770 kB, 200 kB
/// compressed); a file with a larger one was not written by it, and is refused
/// ([`ReplayError::TooLarge`]) rather than read into memory as its headers ask. A replay
/// holds at most about twice this, whatever the file.
pub const MAX_RECORD_LEN: usize = 32 << 20;

/// Bytes asked of the file per read.
pub const READ_SIZE: usize = 64 << 10;

/// How fast a recording plays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    /// At the pace it was recorded (device timestamps).
    Recorded,
    /// One frame per `receive`: as fast as the consumer goes.
    Max,
}

/// Why a recording cannot be replayed.
#[derive(Debug)]
pub enum ReplayError {
    /// The file could not be read.
    Io(std::io::Error),
    /// Not a regular file (`/dev/zero`, a FIFO, a directory): refused before reading.
    NotAFile {
        /// What it is (`a character device`, `a FIFO`, …).
        kind: &'static str,
    },
    /// Not an MCAP file, or damaged before its first message.
    Mcap(String),
    /// A record or chunk larger than [`MAX_RECORD_LEN`]: not a recording of `haptics`, read
    /// no further.
    TooLarge {
        /// Its size as the file gives it (bytes).
        size: u64,
    },
    /// A message is not what `haptics omni|magpen --record` writes.
    Message {
        /// Its topic.
        topic: &'static str,
        /// Index of the message among those on its topic (from 0).
        index: usize,
        /// What was wrong.
        reason: String,
    },
    /// No message at all on the topic the replay needs.
    Empty {
        /// The topic.
        topic: &'static str,
        /// The command that records it.
        recorder: &'static str,
        /// Why reading stopped before the end of the file, if it did (see [`Track`]).
        stopped_early: Option<String>,
    },
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io(e) => write!(f, "{e}"),
            Self::NotAFile { kind } => write!(
                f,
                "not a regular file ({kind}); a recording is an MCAP file (`haptics omni|magpen --record FILE.mcap`)"
            ),
            Self::Mcap(e) => write!(f, "not a readable MCAP file: {e}"),
            Self::TooLarge { size } => write!(
                f,
                "a record or chunk of {size} bytes, more than the {MAX_RECORD_LEN} a replay reads: not a recording of `haptics --record`"
            ),
            Self::Message {
                topic,
                index,
                reason,
            } => write!(f, "{topic} message {index}: {reason}"),
            Self::Empty {
                topic,
                recorder,
                stopped_early: None,
            } => write!(
                f,
                "no {topic} messages (record one with `{recorder} --record FILE.mcap`)"
            ),
            Self::Empty {
                topic,
                stopped_early: Some(why),
                ..
            } => write!(
                f,
                "no {topic} message before the file's first damaged record ({why})"
            ),
        }
    }
}

impl std::error::Error for ReplayError {}

impl From<cli_support::files::FileError> for ReplayError {
    fn from(e: cli_support::files::FileError) -> Self {
        use cli_support::files::FileError;
        match e {
            FileError::NotRegular { kind, .. } => Self::NotAFile { kind },
            FileError::IsDirectory { .. } => Self::NotAFile {
                kind: "a directory",
            },
            FileError::Io { source, .. } => Self::Io(source),
            e => Self::Io(std::io::Error::other(e)),
        }
    }
}

/// What reading a topic on gave.
enum Next {
    /// A message on the topic: its log time (ns) and payload.
    Message(u64, Vec<u8>),
    /// The end of the data: the data end record, or the end of the file between records.
    End,
    /// The first damaged record (a chunk cut short, a bad CRC, a malformed record): why.
    Damaged(String),
}

/// The messages of one topic of an MCAP file, read from it as they are asked for: the file
/// [`READ_SIZE`] bytes at a time into mcap's I/O-free [`MessageReader`].
struct TopicReader {
    file: File,
    mcap: MessageReader,
    topic: &'static str,
}

impl TopicReader {
    /// Opens `path` (a regular file starting with the MCAP magic) to read `topic`.
    fn open(path: &Path, topic: &'static str) -> Result<Self, ReplayError> {
        let mut file = cli_support::files::open_input("FILE", path)?;
        let mut magic = [0u8; 8];
        match file.read_exact(&mut magic) {
            Ok(()) if magic == mcap::MAGIC => {}
            Err(e) if e.kind() != std::io::ErrorKind::UnexpectedEof => {
                return Err(ReplayError::Io(e));
            }
            _ => {
                return Err(ReplayError::Mcap(
                    "the file does not start with the MCAP magic".into(),
                ));
            }
        }
        // No end magic needed: a recording cut by a crash plays up to its damage. Each chunk
        // is decompressed whole and its CRC checked before any of its messages is given, so
        // a damaged chunk gives none.
        let options = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_LEN);
        Ok(Self {
            file,
            mcap: MessageReader::new_with_options(options),
            topic,
        })
    }

    /// The next message on the topic. A record over [`MAX_RECORD_LEN`] and a failed read are
    /// errors; a damaged record ends the readable part ([`Next::Damaged`]).
    fn next(&mut self) -> Result<Next, ReplayError> {
        while let Some(event) = self.mcap.next_event() {
            match event {
                Ok(MessageReadEvent::ReadRequest(need)) => {
                    let buf = self.mcap.insert(need.clamp(1, READ_SIZE));
                    let read = loop {
                        match self.file.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                            Err(e) => return Err(ReplayError::Io(e)),
                        }
                    };
                    // 0: the end of the file.
                    self.mcap.notify_read(read);
                }
                Ok(MessageReadEvent::Message(m)) => {
                    if m.channel.topic == self.topic {
                        return Ok(Next::Message(m.log_time, m.data.into_owned()));
                    }
                }
                Err(
                    McapError::ChunkTooLarge(size) | McapError::RecordTooLarge { len: size, .. },
                ) => {
                    return Err(ReplayError::TooLarge { size });
                }
                Err(e) => return Ok(Next::Damaged(e.to_string())),
            }
        }
        Ok(Next::End)
    }
}

/// Turns one message (its log time in ns, its JSON) into what a replay plays.
type Parse<T> = fn(u64, &serde_json::Value) -> Result<T, String>;

/// The messages of a topic as they are read from the file (from [`Track::messages`]), each
/// parsed; an error ends them. They end at the end of the data or at the first damaged
/// record.
pub struct Messages<T> {
    reader: TopicReader,
    parse: Parse<T>,
    /// Messages given so far.
    index: usize,
    /// At most this many are given.
    limit: usize,
    stopped_early: Option<String>,
    done: bool,
}

impl<T> Messages<T> {
    fn open(
        path: &Path,
        topic: &'static str,
        parse: Parse<T>,
        limit: usize,
    ) -> Result<Self, ReplayError> {
        Ok(Self {
            reader: TopicReader::open(path, topic)?,
            parse,
            index: 0,
            limit,
            stopped_early: None,
            done: false,
        })
    }

    /// Why the messages stopped before the end of the file, once they did: its first damaged
    /// record.
    pub fn stopped_early(&self) -> Option<&str> {
        self.stopped_early.as_deref()
    }
}

impl<T> Iterator for Messages<T> {
    type Item = Result<T, ReplayError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done || self.index >= self.limit {
            return None;
        }
        let item = match self.reader.next() {
            Ok(Next::Message(t, data)) => serde_json::from_slice(&data)
                .map_err(|e| e.to_string())
                .and_then(|v| (self.parse)(t, &v))
                .map_err(|reason| ReplayError::Message {
                    topic: self.reader.topic,
                    index: self.index,
                    reason,
                }),
            Ok(Next::End) => {
                self.done = true;
                return None;
            }
            Ok(Next::Damaged(why)) => {
                self.stopped_early = Some(why);
                self.done = true;
                return None;
            }
            Err(e) => Err(e),
        };
        self.done = item.is_err();
        self.index += 1;
        Some(item)
    }
}

/// The messages on one topic of a recording, checked: read through once, every message
/// parsed, none kept. [`Track::messages`] reads them again, as they play.
#[derive(Debug)]
pub struct Track<T> {
    path: PathBuf,
    topic: &'static str,
    parse: Parse<T>,
    len: usize,
    /// Why reading stopped before the end of the file, if it did: the rest is damaged (a
    /// chunk cut short when the recorder was killed, or corrupted bytes). Everything before
    /// the damage plays; callers tell the user that the replay is partial.
    pub stopped_early: Option<String>,
}

impl<T> Track<T> {
    /// Reads `topic` of `path` through, parsing each message with `parse`: the first that
    /// fails is the error, naming it; none at all is [`ReplayError::Empty`]. The first damaged
    /// record (a chunk cut by a crash, a corrupted one) ends the readable part.
    fn check(
        path: &Path,
        topic: &'static str,
        recorder: &'static str,
        parse: Parse<T>,
    ) -> Result<Self, ReplayError> {
        let mut messages = Messages::open(path, topic, parse, usize::MAX)?;
        let mut len = 0;
        for message in &mut messages {
            message?;
            len += 1;
        }
        let stopped_early = messages.stopped_early;
        if len == 0 {
            return Err(ReplayError::Empty {
                topic,
                recorder,
                stopped_early,
            });
        }
        Ok(Self {
            path: path.to_owned(),
            topic,
            parse,
            len,
            stopped_early,
        })
    }

    /// Messages on the topic, up to the end or the first damaged record.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none (never, once read: that is [`ReplayError::Empty`]).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The messages, in file order, read from the file again as they are taken: as many as
    /// [`Track::len`] (fewer, or an error, if the file changed since).
    pub fn messages(&self) -> Result<Messages<T>, ReplayError> {
        Messages::open(&self.path, self.topic, self.parse, self.len)
    }

    /// A line telling the user that only part of `file` plays, if so: `what` names the
    /// messages ("frames", "pen samples").
    pub fn partial_note(&self, file: &str, what: &str) -> Option<String> {
        self.stopped_early.as_ref().map(|why| {
            format!(
                "{file}: replaying the {} {what} before the first damaged record ({why})",
                self.len
            )
        })
    }
}

/// The board's frames in a recording of `haptics omni --record`, in order.
pub fn read_omni_frames(path: &Path) -> Result<Track<OmniFrame>, ReplayError> {
    Track::check(path, "/omni/frame", "haptics omni", |_, v| {
        frame_from_json(v)
    })
}

/// The pen samples in a recording of `haptics magpen --record` (time in ns, position in m,
/// MagPen frame), in order: the pen on the paper.
pub fn read_magpen_pen(path: &Path) -> Result<Track<(u64, [f64; 2])>, ReplayError> {
    Track::check(path, "/magpen/pen", "haptics magpen", |t, v| {
        let p = &v["pose"]["position"];
        match (p["x"].as_f64(), p["y"].as_f64()) {
            (Some(x), Some(y)) if x.is_finite() && y.is_finite() => Ok((t, [x, y])),
            _ => Err("pose.position.x and .y must be finite numbers".into()),
        }
    })
}

/// One `/omni/frame` message back into the frame the board sent.
fn frame_from_json(v: &serde_json::Value) -> Result<OmniFrame, String> {
    let int = |key: &str| {
        v[key]
            .as_u64()
            .ok_or_else(|| format!("`{key}` missing or not an integer"))
    };
    let seq = u32::try_from(int("seq")?).map_err(|_| "`seq` out of range".to_string())?;
    let timestamp_us = int("device_time_us")?;
    let range = match int("range_gauss")? {
        4 => MagRange::Gauss4,
        8 => MagRange::Gauss8,
        12 => MagRange::Gauss12,
        16 => MagRange::Gauss16,
        g => return Err(format!("`range_gauss` {g} is not 4, 8, 12 or 16")),
    };
    let counts = v["field_counts"]
        .as_array()
        .filter(|a| a.len() == protocol::MAGNETOMETER_COUNT)
        .ok_or("`field_counts` is not 8 sensors")?;
    let mut field_counts = [[0i16; 3]; protocol::MAGNETOMETER_COUNT];
    for (row, sensor) in field_counts.iter_mut().zip(counts) {
        let axes = sensor
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or("`field_counts` entry is not 3 axes")?;
        for (c, a) in row.iter_mut().zip(axes) {
            *c = a
                .as_i64()
                .and_then(|x| i16::try_from(x).ok())
                .ok_or("`field_counts` value is not an i16")?;
        }
    }
    let floats = |key: &str| -> Result<[f32; 3], String> {
        let a = v[key]
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or_else(|| format!("`{key}` is not 3 numbers"))?;
        let mut out = [0f32; 3];
        for (o, x) in out.iter_mut().zip(a) {
            *o = x
                .as_f64()
                .ok_or_else(|| format!("`{key}` holds a non-number"))? as f32;
        }
        Ok(out)
    };
    let current = floats("coil_current_a")?;
    let voltage = floats("coil_voltage_v")?;
    Ok(OmniFrame {
        seq,
        timestamp_us,
        field_counts,
        overflow: OverflowFlags(
            u32::try_from(int("overflow")?).map_err(|_| "`overflow` out of range")?,
        ),
        stale: u8::try_from(int("stale")?).map_err(|_| "`stale` out of range")?,
        range,
        coils: core::array::from_fn(|k| CoilSample {
            voltage: voltage[k],
            current: current[k],
        }),
    })
}

/// Frames a [`ReplayLink`] plays, in order ([`Track::messages`] of [`read_omni_frames`]).
pub type Frames = Box<dyn Iterator<Item = Result<OmniFrame, ReplayError>>>;

/// A recording behind a [`Link`].
pub struct ReplayLink {
    name: String,
    frames: Frames,
    /// The next frame, read ahead of its time.
    next: Option<OmniFrame>,
    /// `frames` gave its last (or failed).
    exhausted: bool,
    pace: Pace,
    /// Wall time and device time of the first frame released.
    origin: Option<(Instant, u64)>,
    decoder: StreamDecoder<HostMessage>,
    outgoing: Vec<u8>,
    config: Option<Config>,
    /// Coil commands received (and ignored).
    pub commands: u64,
}

impl ReplayLink {
    /// Plays `frames` (read as they are needed) at `pace`; `name` is for messages. A frame
    /// that cannot be read ends the link as [`LinkError::Lost`].
    pub fn new(name: String, frames: Frames, pace: Pace) -> Self {
        Self {
            name,
            frames,
            next: None,
            exhausted: false,
            pace,
            origin: None,
            decoder: StreamDecoder::new(),
            outgoing: Vec::new(),
            config: None,
            commands: 0,
        }
    }

    /// The next frame to play, read from the recording if it is not yet.
    fn peek(&mut self) -> Result<Option<OmniFrame>, LinkError> {
        if self.next.is_none() && !self.exhausted {
            match self.frames.next() {
                Some(Ok(frame)) => self.next = Some(frame),
                Some(Err(e)) => {
                    self.exhausted = true;
                    return Err(LinkError::Lost {
                        link: self.name.clone(),
                        reason: format!("the recording cannot be read on: {e}"),
                    });
                }
                None => self.exhausted = true,
            }
        }
        Ok(self.next)
    }

    fn queue(&mut self, message: &DeviceMessage) {
        let mut buf = [0u8; protocol::MAX_FRAME_LEN];
        if let Ok(bytes) = protocol::encode(message, &mut buf) {
            self.outgoing.extend_from_slice(bytes);
        }
    }

    fn hello() -> DeviceMessage {
        DeviceMessage::Hello(DeviceHello {
            protocol: PROTOCOL_VERSION,
            kind: DeviceKind::Omni,
            hardware_revision: 2,
            firmware: protocol::SoftwareVersion {
                major: 0,
                minor: 0,
                patch: 0,
            },
            device_id: 0,
            simulated: true,
        })
    }

    /// Frames due now, encoded into `outgoing`.
    fn release(&mut self) -> Result<(), LinkError> {
        let Some(first) = self.peek()? else {
            return Ok(());
        };
        let (t0, d0) = *self
            .origin
            .get_or_insert((Instant::now(), first.timestamp_us));
        match self.pace {
            Pace::Max => {
                self.next = None;
                self.queue(&DeviceMessage::OmniFrame(first));
            }
            Pace::Recorded => {
                let now = t0.elapsed();
                while let Some(f) = self.peek()? {
                    let due = Duration::from_micros(f.timestamp_us.saturating_sub(d0));
                    if due > now {
                        break;
                    }
                    self.next = None;
                    self.queue(&DeviceMessage::OmniFrame(f));
                }
            }
        }
        Ok(())
    }

    /// When the frame read ahead is due (once the first has been released).
    fn next_due(&self) -> Option<Instant> {
        let (t0, d0) = self.origin?;
        let f = self.next?;
        Some(t0 + Duration::from_micros(f.timestamp_us.saturating_sub(d0)))
    }
}

impl Link for ReplayLink {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let mut answers = Vec::new();
        for m in self.decoder.feed(bytes) {
            match m {
                Ok(HostMessage::Hello(_)) => answers.push(Self::hello()),
                Ok(HostMessage::Configure(c)) => {
                    self.config = Some(c);
                    answers.push(DeviceMessage::ConfigAck(c));
                }
                Ok(HostMessage::RequestStatus) => {
                    if let Some(config) = self.config {
                        answers.push(DeviceMessage::Status(Status {
                            timestamp_us: 0,
                            config,
                            loop_budget: LoopBudget::default(),
                            outputs_enabled: true,
                            latched_fault: None,
                            clamped_commands: 0,
                            last_clamp: None,
                            rejected_commands: 0,
                            decode_errors: 0,
                        }));
                    }
                }
                Ok(HostMessage::SetCoilCurrents(_) | HostMessage::SetCoilDuties(_)) => {
                    self.commands += 1;
                }
                _ => {}
            }
        }
        for a in &answers {
            self.queue(a);
        }
        Ok(())
    }

    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        // Frames start once the host has configured the board (as a real board streams).
        if self.config.is_some() && self.outgoing.is_empty() {
            if self.peek()?.is_none() {
                return Err(LinkError::Ended {
                    link: self.name.clone(),
                });
            }
            if self.pace == Pace::Recorded
                && let Some(due) = self.next_due()
            {
                let until = due.min(deadline);
                let now = Instant::now();
                if until > now {
                    std::thread::sleep(until - now);
                }
            }
            self.release()?;
        }
        out.append(&mut self.outgoing);
        Ok(())
    }

    fn name(&self) -> String {
        self.name.clone()
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use mcap::records::MessageHeader;
    use serde_json::json;

    use super::*;

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("haptics-replay-unit-{}-{name}", std::process::id()))
    }

    fn frame(k: u32) -> OmniFrame {
        let c = i16::try_from(k % 1000).unwrap();
        OmniFrame {
            seq: k,
            timestamp_us: 1_000 * u64::from(k),
            field_counts: core::array::from_fn(|s| [c, -c, i16::try_from(s).unwrap()]),
            overflow: OverflowFlags(k % 3),
            stale: 0,
            range: MagRange::Gauss16,
            coils: [CoilSample {
                voltage: 0.5,
                current: 0.25,
            }; 3],
        }
    }

    /// `/omni/frame` as `haptics omni --record` writes it (the fields replay reads).
    fn frame_json(f: &OmniFrame) -> serde_json::Value {
        json!({
            "seq": f.seq,
            "device_time_us": f.timestamp_us,
            "field_counts": f.field_counts,
            "range_gauss": f.range.full_scale_gauss(),
            "overflow": f.overflow.0,
            "stale": f.stale,
            "coil_current_a": f.coils.map(|c| c.current),
            "coil_voltage_v": f.coils.map(|c| c.voltage),
        })
    }

    /// An Omni recording of `n` frames, each followed by a message on another topic, in
    /// zstd chunks of about 4 kB; its bytes.
    fn recording(n: u32) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(4096))
            .create(&mut out)
            .unwrap();
        let schema = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let frames = w
            .add_channel(schema, "/omni/frame", "json", &BTreeMap::new())
            .unwrap();
        let other = w
            .add_channel(schema, "/omni/pose", "json", &BTreeMap::new())
            .unwrap();
        for k in 0..n {
            for (channel, value) in [
                (frames, frame_json(&frame(k))),
                (other, json!({ "pose": k })),
            ] {
                let header = MessageHeader {
                    channel_id: channel,
                    sequence: k,
                    log_time: u64::from(k),
                    publish_time: u64::from(k),
                };
                w.write_to_known_channel(&header, &serde_json::to_vec(&value).unwrap())
                    .unwrap();
            }
        }
        w.finish().unwrap();
        drop(w);
        out.into_inner()
    }

    /// Where each chunk record starts and ends.
    fn chunks(bytes: &[u8]) -> Vec<(usize, usize)> {
        let (mut at, mut out) = (8, Vec::new());
        while at + 9 <= bytes.len() {
            let len = usize::try_from(u64::from_le_bytes(
                bytes[at + 1..at + 9].try_into().unwrap(),
            ))
            .unwrap();
            if bytes[at] == mcap::records::op::CHUNK {
                out.push((at, at + 9 + len));
            }
            at += 9 + len;
        }
        out
    }

    fn played(track: &Track<OmniFrame>) -> Vec<OmniFrame> {
        track.messages().unwrap().map(Result::unwrap).collect()
    }

    #[test]
    fn a_recording_streams_every_frame_in_order_twice_alike() {
        let path = temp("whole.mcap");
        std::fs::write(&path, recording(600)).unwrap();
        let track = read_omni_frames(&path).unwrap();
        assert_eq!(track.len(), 600);
        assert_eq!(track.stopped_early, None);
        assert_eq!(track.partial_note("f", "frames"), None);
        let expected: Vec<OmniFrame> = (0..600).map(frame).collect();
        assert_eq!(played(&track), expected);
        assert_eq!(played(&track), expected);
        // No pen samples in it.
        assert!(matches!(
            read_magpen_pen(&path),
            Err(ReplayError::Empty {
                topic: "/magpen/pen",
                stopped_early: None,
                ..
            })
        ));
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn a_recording_cut_anywhere_plays_its_whole_chunks_before_the_cut() {
        let bytes = recording(600);
        let all = chunks(&bytes);
        assert!(all.len() > 10, "{} chunks", all.len());
        let path = temp("cut.mcap");
        let mut before = 0;
        for (k, &(start, end)) in all.iter().enumerate() {
            // Cut inside chunk k: the frames of the chunks before it play, with a note.
            std::fs::write(&path, &bytes[..start + (end - start) / 2]).unwrap();
            match read_omni_frames(&path) {
                Ok(track) => {
                    assert!(k > 0);
                    let note = track.partial_note("f", "frames").unwrap();
                    assert!(note.contains(&format!("replaying the {} frames", track.len())));
                    let frames = played(&track);
                    assert_eq!(frames.len(), track.len());
                    assert!(frames.len() > before || k == 1, "chunk {k}");
                    assert_eq!(
                        frames,
                        (0..).map(frame).take(frames.len()).collect::<Vec<_>>()
                    );
                    before = frames.len();
                }
                Err(ReplayError::Empty {
                    stopped_early: Some(_),
                    ..
                }) => assert_eq!(k, 0, "chunk {k}"),
                Err(e) => panic!("chunk {k}: {e}"),
            }
        }
        // Cut between two records (no end magic, no summary): all before plays, no note.
        let (_, end) = all[3];
        std::fs::write(&path, &bytes[..end]).unwrap();
        let track = read_omni_frames(&path).unwrap();
        assert!(!track.is_empty() && track.stopped_early.is_none());
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn a_damaged_chunk_plays_none_of_its_frames() {
        let mut bytes = recording(600);
        let all = chunks(&bytes);
        let path = temp("crc.mcap");
        std::fs::write(&path, &bytes[..all[2].0]).unwrap();
        let before = read_omni_frames(&path).unwrap().len();
        // One byte of chunk 2's compressed records flipped.
        bytes[all[2].1 - 10] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let track = read_omni_frames(&path).unwrap();
        assert_eq!(track.len(), before);
        assert!(track.stopped_early.is_some());
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn a_chunk_or_record_larger_than_the_limit_is_refused() {
        let bytes = recording(100);
        let path = temp("large.mcap");
        // Chunk 1 claims 1 TiB of records (the uncompressed size, 16 bytes into its content).
        let (start, _) = chunks(&bytes)[1];
        let mut huge = bytes.clone();
        huge[start + 9 + 16..start + 9 + 24].copy_from_slice(&(1u64 << 40).to_le_bytes());
        std::fs::write(&path, &huge).unwrap();
        let e = read_omni_frames(&path).unwrap_err();
        assert!(
            matches!(e, ReplayError::TooLarge { size } if size == 1 << 40),
            "{e:?}"
        );
        assert!(
            e.to_string()
                .contains("of 1099511627776 bytes, more than the 33554432 a replay reads"),
            "{e}"
        );
        // The header record (the first after the magic) claims 1 GiB.
        let mut huge = bytes;
        huge[9..17].copy_from_slice(&(1u64 << 30).to_le_bytes());
        std::fs::write(&path, &huge).unwrap();
        assert!(matches!(
            read_omni_frames(&path),
            Err(ReplayError::TooLarge { size }) if size == 1 << 30
        ));
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn only_regular_files_starting_with_the_magic_are_read() {
        for (path, kind) in [
            ("/dev/zero", "a character device"),
            ("/dev/urandom", "a character device"),
            ("/tmp", "a directory"),
        ] {
            let e = read_omni_frames(Path::new(path)).unwrap_err();
            assert!(
                matches!(e, ReplayError::NotAFile { kind: k } if k == kind),
                "{path}: {e:?}"
            );
        }
        let fifo = temp("fifo");
        let _ = std::fs::remove_file(&fifo);
        if std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .is_ok_and(|s| s.success())
        {
            // Refused without opening it (which would wait for a writer).
            let e = read_magpen_pen(&fifo).unwrap_err();
            assert!(
                e.to_string().starts_with("not a regular file (a FIFO)"),
                "{e}"
            );
            std::fs::remove_file(&fifo).ok();
        }
        let short = temp("short.mcap");
        for content in [&b""[..], b"\x89MCA", b"hello, I am not an MCAP file"] {
            std::fs::write(&short, content).unwrap();
            let e = read_omni_frames(&short).unwrap_err();
            assert_eq!(
                e.to_string(),
                "not a readable MCAP file: the file does not start with the MCAP magic"
            );
        }
        std::fs::remove_file(&short).ok();
        assert!(matches!(
            read_omni_frames(Path::new("/nonexistent/x.mcap")),
            Err(ReplayError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound
        ));
    }

    #[test]
    fn the_link_plays_frames_as_they_are_read_and_a_read_error_loses_it() {
        let frames: Vec<Result<OmniFrame, ReplayError>> = vec![
            Ok(frame(1)),
            Ok(frame(2)),
            Err(ReplayError::Mcap("gone".into())),
        ];
        let mut link = ReplayLink::new("replay:x".into(), Box::new(frames.into_iter()), Pace::Max);
        link.config = Some(board::omni::OmniSettings::live(10.0).config());
        let mut decoder = StreamDecoder::<DeviceMessage>::new();
        for k in [1, 2] {
            let mut out = Vec::new();
            link.receive(&mut out, Instant::now()).unwrap();
            let got: Vec<_> = decoder.feed(&out).map(Result::unwrap).collect();
            assert_eq!(got, [DeviceMessage::OmniFrame(frame(k))]);
        }
        let e = link.receive(&mut Vec::new(), Instant::now()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "replay:x: the board went away: the recording cannot be read on: not a readable MCAP file: gone"
        );
        // Frames that simply end, end the link.
        let mut link = ReplayLink::new("replay:y".into(), Box::new(std::iter::empty()), Pace::Max);
        link.config = Some(board::omni::OmniSettings::live(10.0).config());
        assert!(matches!(
            link.receive(&mut Vec::new(), Instant::now()),
            Err(LinkError::Ended { .. })
        ));
    }
}
