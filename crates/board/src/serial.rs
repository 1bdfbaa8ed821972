//! A board on a serial port: the Teensy's USB CDC port (`/dev/ttyACM0`), or a pseudo-terminal
//! served by `haptics virtual-board`.
//!
//! [`SerialLink::open`] opens the port the way the board needs it: raw mode (no echo, no line
//! editing, binary-clean), exclusive (`TIOCEXCL` plus an exclusive `flock`, so a second
//! `haptics` gets a clear "busy" instead of stealing half the bytes), and with whatever the
//! kernel buffered before we opened it discarded. The baud rate does not matter for USB CDC
//! (it runs at USB speed).
//!
//! [`Link::receive`] waits in `poll` until a byte arrives or the deadline passes, so nothing
//! blocks longer than the caller's deadline. End of file, `EIO`, `ENXIO` and a hang-up (the
//! board unplugged, the pty master closed) end the link: [`LinkError::Lost`], and the port is
//! closed at once so that a board plugged back in gets its old name again (a port still held
//! open makes the kernel give the new device the next free name, `/dev/ttyACM1`).
//!
//! [`SerialLink::reopen`] waits for the board to come back: it retries opening the same path
//! every [`REOPEN_EVERY`] until a deadline. If the path does not reappear but the board was a
//! USB device with a serial number, a port with the same vendor, product and serial number is
//! taken instead (a Teensy's USB serial number is unique per board and survives resets).
//! Opening `/dev/serial/by-id/...` in the first place gives the same effect through udev's
//! stable names. After a reopen the board may have reset: handshake again.

use std::fmt;
use std::io::{Read, Write};
use std::os::unix::fs::FileTypeExt;
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, SerialPort, SerialPortType, TTYPort};

use crate::link::{Link, LinkError};

/// How often [`SerialLink::reopen`] tries again.
pub const REOPEN_EVERY: Duration = Duration::from_millis(200);

/// How long a write may block before the board counts as gone (it stopped reading).
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Why a serial port could not be opened.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OpenError {
    /// Nothing at that path (or the device behind it is gone).
    NotFound {
        /// The path given.
        path: String,
    },
    /// The port exists but this user may not open it.
    PermissionDenied {
        /// The path given.
        path: String,
    },
    /// Another program has the port open (exclusive mode: `TIOCEXCL` / `flock`).
    Busy {
        /// The path given.
        path: String,
        /// Processes that hold it open, as `pid (name)`, where `/proc` tells.
        holders: Vec<String>,
    },
    /// The path is not a terminal device.
    NotATty {
        /// The path given.
        path: String,
    },
    /// Anything else the system said.
    Other {
        /// The path given.
        path: String,
        /// What the system said.
        reason: String,
    },
}

impl OpenError {
    /// The path the error is about.
    pub fn path(&self) -> &str {
        match self {
            Self::NotFound { path }
            | Self::PermissionDenied { path }
            | Self::Busy { path, .. }
            | Self::NotATty { path }
            | Self::Other { path, .. } => path,
        }
    }
}

impl fmt::Display for OpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotFound { path } => write!(
                f,
                "{path}: no such port: is the board plugged in? `haptics devices` lists the serial ports"
            ),
            Self::PermissionDenied { path } => write!(
                f,
                "{path}: permission denied: add yourself to the `dialout` group (`sudo usermod -aG dialout $USER`, then log in again) or install the Teensy udev rules"
            ),
            Self::Busy { path, holders } => {
                write!(
                    f,
                    "{path} is busy: another program (maybe another `haptics`) has it open"
                )?;
                if !holders.is_empty() {
                    write!(f, " ({})", holders.join(", "))?;
                }
                write!(f, "; close it and try again")
            }
            Self::NotATty { path } => write!(
                f,
                "{path} is not a serial port: give the board's port, such as /dev/ttyACM0 (`haptics devices` lists them)"
            ),
            Self::Other { path, reason } => write!(f, "{path}: cannot open the port: {reason}"),
        }
    }
}

impl std::error::Error for OpenError {}

/// What identifies a USB serial device across unplugging.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UsbIdentity {
    /// USB vendor ID.
    pub vid: u16,
    /// USB product ID.
    pub pid: u16,
    /// USB serial number, if the device has one.
    pub serial_number: Option<String>,
    /// Manufacturer string.
    pub manufacturer: Option<String>,
    /// Product string.
    pub product: Option<String>,
}

impl From<serialport::UsbPortInfo> for UsbIdentity {
    fn from(u: serialport::UsbPortInfo) -> Self {
        Self {
            vid: u.vid,
            pid: u.pid,
            serial_number: u.serial_number,
            manufacturer: u.manufacturer,
            product: u.product,
        }
    }
}

/// The USB identity of the port at `path` (following symlinks), if it is a USB port.
pub fn usb_identity(path: &str) -> Option<UsbIdentity> {
    let wanted = std::fs::canonicalize(path).ok()?;
    system_ports().into_iter().find_map(|p| match p.port_type {
        SerialPortType::UsbPort(u)
            if std::fs::canonicalize(&p.port_name).ok().as_ref() == Some(&wanted) =>
        {
            Some(UsbIdentity::from(u))
        }
        _ => None,
    })
}

/// The serial ports the system knows (`/sys/class/tty` on Linux); none if it cannot tell.
pub fn system_ports() -> Vec<serialport::SerialPortInfo> {
    // serialport panics if /sys/class/tty is missing (a container without sysfs).
    if cfg!(target_os = "linux") && !std::path::Path::new("/sys/class/tty").is_dir() {
        return Vec::new();
    }
    serialport::available_ports().unwrap_or_default()
}

/// A board behind a serial port.
pub struct SerialLink {
    /// The path given to [`SerialLink::open`].
    path: String,
    /// The path open now (another one after a reopen by USB serial number).
    current: String,
    port: Option<TTYPort>,
    usb: Option<UsbIdentity>,
    /// Why the link was lost, once it was.
    lost: Option<String>,
    buf: Vec<u8>,
}

impl fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SerialLink")
            .field("path", &self.path)
            .field("current", &self.current)
            .field("open", &self.port.is_some())
            .field("usb", &self.usb)
            .field("lost", &self.lost)
            .finish()
    }
}

impl SerialLink {
    /// Opens the port at `path` (raw, exclusive, input discarded).
    pub fn open(path: &str) -> Result<SerialLink, OpenError> {
        let port = open_port(path)?;
        Ok(SerialLink {
            path: path.to_owned(),
            current: path.to_owned(),
            port: Some(port),
            usb: usb_identity(path),
            lost: None,
            buf: vec![0; 4096],
        })
    }

    /// The path given to [`SerialLink::open`].
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The path open now: the one given, or after [`SerialLink::reopen`] found the board
    /// under another name, that one.
    pub fn current_path(&self) -> &str {
        &self.current
    }

    /// The board's USB identity when it was opened (`None` for a pty or a non-USB port).
    pub fn usb(&self) -> Option<&UsbIdentity> {
        self.usb.as_ref()
    }

    /// True while the port is open (not lost).
    pub fn is_open(&self) -> bool {
        self.port.is_some()
    }

    /// Closes the port (a later [`SerialLink::reopen`] opens it again).
    pub fn close(&mut self) {
        self.port = None;
    }

    /// Waits for the board to come back after it was lost (or closed): tries to open the same
    /// path, or a USB port with the same serial number, every [`REOPEN_EVERY`] until
    /// `deadline`; returns the last reason it could not when the deadline passes. Handshake
    /// again afterwards: the board may have reset.
    pub fn reopen(&mut self, deadline: Instant) -> Result<(), OpenError> {
        self.port = None;
        loop {
            let result = open_port(&self.path).map(|p| (p, self.path.clone()));
            let result = match (result, self.same_serial_elsewhere()) {
                (Err(OpenError::NotFound { .. }), Some(other)) => {
                    open_port(&other).map(|p| (p, other))
                }
                (r, _) => r,
            };
            match result {
                Ok((port, current)) => {
                    self.port = Some(port);
                    self.current = current;
                    self.lost = None;
                    return Ok(());
                }
                Err(e) => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Err(e);
                    }
                    std::thread::sleep(REOPEN_EVERY.min(deadline - now));
                }
            }
        }
    }

    /// Another port with this board's vendor, product and serial number.
    fn same_serial_elsewhere(&self) -> Option<String> {
        let usb = self.usb.as_ref()?;
        let serial = usb.serial_number.as_ref()?;
        system_ports().into_iter().find_map(|p| match p.port_type {
            SerialPortType::UsbPort(u)
                if u.vid == usb.vid
                    && u.pid == usb.pid
                    && u.serial_number.as_ref() == Some(serial) =>
            {
                Some(p.port_name)
            }
            _ => None,
        })
    }

    /// Marks the link lost (closing the port) and returns the error.
    fn lose(&mut self, reason: String) -> LinkError {
        self.port = None;
        self.lost = Some(reason.clone());
        LinkError::Lost {
            link: self.current.clone(),
            reason,
        }
    }

    fn port(&mut self) -> Result<&mut TTYPort, LinkError> {
        match self.port.as_mut() {
            Some(p) => Ok(p),
            None => Err(LinkError::Lost {
                link: self.current.clone(),
                reason: self
                    .lost
                    .clone()
                    .unwrap_or_else(|| "the port is closed".into()),
            }),
        }
    }
}

/// Whether a read or write error means the board is gone (rather than "nothing yet").
fn is_gone(e: &std::io::Error) -> bool {
    use std::io::ErrorKind as K;
    !matches!(e.kind(), K::TimedOut | K::WouldBlock | K::Interrupted)
}

impl Link for SerialLink {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let port = self.port()?;
        let _ = port.set_timeout(WRITE_TIMEOUT);
        match port.write_all(bytes) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Err(self.lose(format!(
                "it stopped reading: a write blocked for {}",
                crate::handshake::seconds(WRITE_TIMEOUT)
            ))),
            Err(e) => Err(self.lose(e.to_string())),
        }
    }

    fn receive(&mut self, out: &mut Vec<u8>, deadline: Instant) -> Result<(), LinkError> {
        let mut buf = std::mem::take(&mut self.buf);
        let result = self.receive_into(out, deadline, &mut buf);
        self.buf = buf;
        result
    }

    fn name(&self) -> String {
        self.current.clone()
    }
}

impl SerialLink {
    fn receive_into(
        &mut self,
        out: &mut Vec<u8>,
        deadline: Instant,
        buf: &mut [u8],
    ) -> Result<(), LinkError> {
        loop {
            let wait = deadline.saturating_duration_since(Instant::now());
            let port = self.port()?;
            let _ = port.set_timeout(wait);
            match port.read(buf) {
                Ok(0) => return Err(self.lose("end of file".into())),
                Ok(n) => {
                    out.extend_from_slice(buf.get(..n).unwrap_or_default());
                    return Ok(());
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {
                    if Instant::now() >= deadline {
                        return Ok(());
                    }
                }
                Err(e) if !is_gone(&e) => return Ok(()),
                Err(e) => {
                    let reason = match e.kind() {
                        std::io::ErrorKind::BrokenPipe => "the port hung up".to_owned(),
                        _ => e.to_string(),
                    };
                    return Err(self.lose(reason));
                }
            }
        }
    }
}

/// Opens `path` raw and exclusive, discarding what the kernel buffered.
fn open_port(path: &str) -> Result<TTYPort, OpenError> {
    let owned = || path.to_owned();
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => OpenError::NotFound { path: owned() },
        std::io::ErrorKind::PermissionDenied => OpenError::PermissionDenied { path: owned() },
        _ => OpenError::Other {
            path: owned(),
            reason: e.to_string(),
        },
    })?;
    if !meta.file_type().is_char_device() {
        return Err(OpenError::NotATty { path: owned() });
    }
    let port = serialport::new(path, 115_200)
        .timeout(Duration::from_millis(10))
        .open_native()
        .map_err(|e| classify(path, &e))?;
    // Whatever the board sent before we opened is stale; the handshake starts afresh.
    let _ = port.clear(ClearBuffer::Input);
    Ok(port)
}

/// Turns serialport's error (it keeps the kind and errno text, not the errno) into ours.
fn classify(path: &str, e: &serialport::Error) -> OpenError {
    use serialport::ErrorKind as K;
    let path = path.to_owned();
    let text = e.description.to_lowercase();
    match e.kind {
        // serialport reports EBUSY (TIOCEXCL held) and a held flock as `NoDevice`.
        K::NoDevice => OpenError::Busy {
            holders: holders(&path),
            path,
        },
        K::Io(std::io::ErrorKind::NotFound) => OpenError::NotFound { path },
        K::Io(std::io::ErrorKind::PermissionDenied) => OpenError::PermissionDenied { path },
        // ENOTTY: nix says "Not a typewriter", libc "Inappropriate ioctl for device".
        // EINVAL: a character device that refuses the terminal ioctls (/dev/urandom); a
        // real port at 115200 baud does not.
        _ if text.contains("typewriter")
            || text.contains("inappropriate ioctl")
            || text.contains("invalid argument") =>
        {
            OpenError::NotATty { path }
        }
        _ if text.contains("no such device") => OpenError::NotFound { path },
        _ if text.contains("busy") => OpenError::Busy {
            holders: holders(&path),
            path,
        },
        _ => OpenError::Other {
            path,
            reason: e.description.clone(),
        },
    }
}

/// Processes holding `path` open, as `pid (name)`: a scan of `/proc/*/fd` (best effort; only
/// processes this user may inspect).
fn holders(path: &str) -> Vec<String> {
    let Ok(target) = std::fs::canonicalize(path) else {
        return Vec::new();
    };
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for entry in procs.flatten() {
        let name = entry.file_name();
        let Some(pid) = name
            .to_str()
            .filter(|s| s.bytes().all(|b| b.is_ascii_digit()))
        else {
            continue;
        };
        let Ok(fds) = std::fs::read_dir(entry.path().join("fd")) else {
            continue;
        };
        if fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == target))
        {
            let comm = std::fs::read_to_string(entry.path().join("comm")).unwrap_or_default();
            let me = if pid == std::process::id().to_string() {
                ", this program"
            } else {
                ""
            };
            found.push(format!("pid {pid} ({}{me})", comm.trim()));
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_port_is_not_found_with_the_hint() {
        let e = SerialLink::open("/dev/nonexistent-haptics-port").unwrap_err();
        assert_eq!(
            e,
            OpenError::NotFound {
                path: "/dev/nonexistent-haptics-port".into()
            }
        );
        assert!(e.to_string().contains("haptics devices"), "{e}");
    }

    #[test]
    fn files_and_non_tty_devices_are_not_serial_ports() {
        let file = std::env::temp_dir().join(format!("haptics-not-a-tty-{}", std::process::id()));
        std::fs::write(&file, b"x").unwrap();
        let path = file.to_str().unwrap();
        assert!(matches!(
            SerialLink::open(path),
            Err(OpenError::NotATty { .. })
        ));
        std::fs::remove_file(&file).unwrap();
        // /dev/null refuses the terminal ioctls with ENOTTY, /dev/urandom with EINVAL.
        for dev in ["/dev/null", "/dev/urandom"] {
            let e = SerialLink::open(dev).unwrap_err();
            assert!(matches!(e, OpenError::NotATty { .. }), "{dev}: {e:?}");
            assert!(e.to_string().contains("not a serial port"), "{e}");
        }
    }

    #[test]
    fn a_pty_carries_bytes_both_ways_and_a_second_open_is_busy() {
        let (mut master, slave) = TTYPort::pair().unwrap();
        let path = slave.name().unwrap();
        let mut link = SerialLink::open(&path).unwrap();
        assert!(link.usb().is_none());
        let e = SerialLink::open(&path).unwrap_err();
        assert!(matches!(e, OpenError::Busy { .. }), "{e:?}");
        let text = e.to_string();
        assert!(
            text.contains("is busy") && text.contains("this program"),
            "{text}"
        );

        link.send(&[1, 2, 0, 3]).unwrap();
        let mut got = [0u8; 4];
        master.set_timeout(Duration::from_secs(2)).unwrap();
        master.read_exact(&mut got).unwrap();
        assert_eq!(got, [1, 2, 0, 3], "binary-clean, no echo processing");

        master.write_all(&[0, 9, 8, 0x0a, 0x0d, 0x03]).unwrap();
        let mut out = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(2);
        while out.len() < 6 {
            link.receive(&mut out, deadline).unwrap();
            assert!(Instant::now() < deadline);
        }
        assert_eq!(out, [0, 9, 8, 0x0a, 0x0d, 0x03]);

        // Nothing to read: returns at the deadline, not before, not much after.
        let t = Instant::now();
        link.receive(&mut out, t + Duration::from_millis(100))
            .unwrap();
        let waited = t.elapsed();
        assert!(
            waited >= Duration::from_millis(95) && waited < Duration::from_millis(600),
            "{waited:?}"
        );
        // A past deadline returns at once.
        let t = Instant::now();
        link.receive(&mut out, t).unwrap();
        assert!(t.elapsed() < Duration::from_millis(100));

        // Closing frees the port for the next program.
        drop(link);
        SerialLink::open(&path).unwrap();
        drop(slave);
    }

    #[test]
    fn the_pty_master_closing_is_a_lost_link_within_milliseconds() {
        let (master, slave) = TTYPort::pair().unwrap();
        let path = slave.name().unwrap();
        let mut link = SerialLink::open(&path).unwrap();
        drop(slave);
        let closer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            drop(master);
            Instant::now()
        });
        let mut out = Vec::new();
        let err = loop {
            match link.receive(&mut out, Instant::now() + Duration::from_secs(5)) {
                Ok(()) => {}
                Err(e) => break e,
            }
        };
        let closed = closer.join().unwrap();
        let lag = closed.elapsed();
        assert!(lag < Duration::from_millis(200), "{lag:?}");
        assert!(err.to_string().contains("went away"), "{err}");
        assert!(!link.is_open());
        // Later calls say the same, without touching a closed fd.
        assert!(link.send(&[0]).is_err());
        assert!(
            link.receive(&mut out, Instant::now() + Duration::from_millis(10))
                .is_err()
        );
    }

    #[test]
    fn reopen_finds_the_board_again_under_its_path() {
        let dir = std::env::temp_dir().join(format!("haptics-reopen-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link_path = dir.join("board");
        let _ = std::fs::remove_file(&link_path);
        let (m1, s1) = TTYPort::pair().unwrap();
        std::os::unix::fs::symlink(s1.name().unwrap(), &link_path).unwrap();
        let mut link = SerialLink::open(link_path.to_str().unwrap()).unwrap();
        // Unplug: the device and its name vanish; a new one appears later under the name.
        drop(m1);
        drop(s1);
        std::fs::remove_file(&link_path).unwrap();
        let mut out = Vec::new();
        assert!(
            link.receive(&mut out, Instant::now() + Duration::from_secs(2))
                .is_err()
        );
        // Not back yet: reopening gives up at its deadline with the reason.
        let t = Instant::now();
        let e = link
            .reopen(Instant::now() + Duration::from_millis(500))
            .unwrap_err();
        let waited = t.elapsed();
        assert!(waited >= Duration::from_millis(450), "{waited:?}");
        assert!(matches!(e, OpenError::NotFound { .. }), "{e:?}");
        let plug = link_path.clone();
        let replug = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            let (m2, s2) = TTYPort::pair().unwrap();
            std::os::unix::fs::symlink(s2.name().unwrap(), &plug).unwrap();
            (m2, s2)
        });
        link.reopen(Instant::now() + Duration::from_secs(5))
            .unwrap();
        let (mut m2, _s2) = replug.join().unwrap();
        link.send(b"back").unwrap();
        let mut got = [0u8; 4];
        m2.set_timeout(Duration::from_secs(2)).unwrap();
        m2.read_exact(&mut got).unwrap();
        assert_eq!(&got, b"back");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
