//! A recording standing in for a board (`--device replay:FILE.mcap`): the sensor frames of an
//! Omni recording (`/omni/frame`, written by `haptics omni --record`) played back over a
//! [`Link`], so the live loop re-runs tracking and control on them exactly as it ran live.
//!
//! The replayed board answers the handshake (a simulated Omni), acknowledges the
//! configuration, reports a clean status, and ignores coil commands (it counts them). Frames
//! come at their recorded pace ([`Pace::Recorded`], from their device timestamps) or one per
//! `receive` ([`Pace::Max`]: as fast as the loop takes them, every frame answered). After the
//! last frame the link reports [`LinkError::Ended`], which ends the loop cleanly.

use std::collections::VecDeque;
use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant};

use protocol::device::{
    CoilSample, DeviceHello, DeviceKind, LoopBudget, OmniFrame, OverflowFlags, Status,
};
use protocol::{Config, DeviceMessage, HostMessage, MagRange, PROTOCOL_VERSION, StreamDecoder};

use board::{Link, LinkError};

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
    /// Not an MCAP file, or damaged before its first message.
    Mcap(String),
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

/// The messages on one topic of a recording, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct Track<T> {
    /// What was read.
    pub messages: Vec<T>,
    /// Why reading stopped before the end of the file, if it did: the rest is damaged (a
    /// chunk cut short when the recorder was killed, or corrupted bytes). Everything before
    /// the damage is in `messages`; callers tell the user that the replay is partial.
    pub stopped_early: Option<String>,
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io(e) => write!(f, "{e}"),
            Self::Mcap(e) => write!(f, "not a readable MCAP file: {e}"),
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

impl<T> Track<T> {
    /// A line telling the user that only part of `file` plays, if so: `what` names the
    /// messages ("frames", "pen samples").
    pub fn partial_note(&self, file: &str, what: &str) -> Option<String> {
        self.stopped_early.as_ref().map(|why| {
            format!(
                "{file}: replaying the {} {what} before the first damaged record ({why})",
                self.messages.len()
            )
        })
    }
}

/// Every message on `topic` (log time in ns, the JSON payload), in file order. The first
/// damaged record (a chunk cut by a crash, a corrupted one) ends the readable part.
fn read_topic(
    path: &Path,
    topic: &'static str,
    recorder: &'static str,
) -> Result<Track<(u64, serde_json::Value)>, ReplayError> {
    let bytes = std::fs::read(path).map_err(ReplayError::Io)?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(ReplayError::Mcap(
            "the file does not start with the MCAP magic".into(),
        ));
    }
    let options = enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic);
    let stream = mcap::read::MessageStream::new_with_options(&bytes, options)
        .map_err(|e| ReplayError::Mcap(e.to_string()))?;
    let mut out = Vec::new();
    let mut stopped_early = None;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                stopped_early = Some(e.to_string());
                break;
            }
        };
        if message.channel.topic != topic {
            continue;
        }
        let value = serde_json::from_slice(&message.data).map_err(|e| ReplayError::Message {
            topic,
            index: out.len(),
            reason: e.to_string(),
        })?;
        out.push((message.log_time, value));
    }
    if out.is_empty() {
        return Err(ReplayError::Empty {
            topic,
            recorder,
            stopped_early,
        });
    }
    Ok(Track {
        messages: out,
        stopped_early,
    })
}

/// Each message of `track` through `parse`; the first that fails is the error, naming it.
fn parse_track<T>(
    track: Track<(u64, serde_json::Value)>,
    topic: &'static str,
    parse: impl Fn(u64, &serde_json::Value) -> Result<T, String>,
) -> Result<Track<T>, ReplayError> {
    let messages = track
        .messages
        .iter()
        .enumerate()
        .map(|(index, (t, v))| {
            parse(*t, v).map_err(|reason| ReplayError::Message {
                topic,
                index,
                reason,
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(Track {
        messages,
        stopped_early: track.stopped_early,
    })
}

/// The board's frames in a recording of `haptics omni --record`, in order.
pub fn read_omni_frames(path: &Path) -> Result<Track<OmniFrame>, ReplayError> {
    const TOPIC: &str = "/omni/frame";
    let track = read_topic(path, TOPIC, "haptics omni")?;
    parse_track(track, TOPIC, |_, v| frame_from_json(v))
}

/// The pen samples in a recording of `haptics magpen --record` (time in ns, position in m,
/// MagPen frame), in order: the pen on the paper.
pub fn read_magpen_pen(path: &Path) -> Result<Track<(u64, [f64; 2])>, ReplayError> {
    const TOPIC: &str = "/magpen/pen";
    let track = read_topic(path, TOPIC, "haptics magpen")?;
    parse_track(track, TOPIC, |t, v| {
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

/// A recording behind a [`Link`].
pub struct ReplayLink {
    name: String,
    frames: VecDeque<OmniFrame>,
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
    /// Plays `frames` (from [`read_omni_frames`]) at `pace`; `name` is for messages.
    pub fn new(name: String, frames: Vec<OmniFrame>, pace: Pace) -> Self {
        Self {
            name,
            frames: frames.into(),
            pace,
            origin: None,
            decoder: StreamDecoder::new(),
            outgoing: Vec::new(),
            config: None,
            commands: 0,
        }
    }

    /// Frames not played yet.
    pub fn remaining(&self) -> usize {
        self.frames.len()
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
    fn release(&mut self) {
        let Some(first) = self.frames.front().copied() else {
            return;
        };
        let (t0, d0) = *self
            .origin
            .get_or_insert((Instant::now(), first.timestamp_us));
        match self.pace {
            Pace::Max => {
                if let Some(f) = self.frames.pop_front() {
                    self.queue(&DeviceMessage::OmniFrame(f));
                }
            }
            Pace::Recorded => {
                let now = t0.elapsed();
                while let Some(f) = self.frames.front().copied() {
                    let due = Duration::from_micros(f.timestamp_us.saturating_sub(d0));
                    if due > now {
                        break;
                    }
                    self.frames.pop_front();
                    self.queue(&DeviceMessage::OmniFrame(f));
                }
            }
        }
    }

    fn next_due(&self) -> Option<Instant> {
        let (t0, d0) = self.origin?;
        let f = self.frames.front()?;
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
        if self.config.is_some() {
            if self.frames.is_empty() && self.outgoing.is_empty() {
                return Err(LinkError::Ended {
                    link: self.name.clone(),
                });
            }
            if self.outgoing.is_empty() {
                if self.pace == Pace::Recorded
                    && let Some(due) = self.next_due()
                {
                    let until = due.min(deadline);
                    let now = Instant::now();
                    if until > now {
                        std::thread::sleep(until - now);
                    }
                }
                self.release();
            }
        }
        out.append(&mut self.outgoing);
        Ok(())
    }

    fn name(&self) -> String {
        self.name.clone()
    }
}
