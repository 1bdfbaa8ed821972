//! `haptics devices`: the serial ports of this machine and the boards behind them.
//!
//! Lists the system's serial ports (`/sys/class/tty` on Linux) with their type, USB vendor and
//! product IDs and serial number; every USB port is probed with the protocol handshake
//! ([`board::handshake::connect`], short timeout) and shows the board's identity — kind,
//! hardware revision, firmware and protocol versions, board ID, whether it is simulated — or
//! why not (busy, no answer, another protocol version). Ports that are not USB are listed,
//! not probed (bytes sent to an unknown serial device could mean anything to it). Ports
//! named on the command line (`haptics devices /dev/pts/5`) are probed whatever they are:
//! that is how a pty of `haptics virtual-board` is checked.
//!
//! A probe is a full handshake: a board running this project's firmware starts streaming
//! frames afterwards, with its outputs off (nothing commands them), until the next host.

use std::fmt;
use std::time::Duration;

use clap::Args;
use protocol::ProtocolVersion;
use protocol::device::DeviceHello;
use serialport::SerialPortType;

use board::handshake::{ConnectError, connect, kind_name};
use board::serial::{OpenError, SerialLink, UsbIdentity, system_ports, usb_identity};

/// `haptics devices` flags.
#[derive(Args, Debug, Clone)]
pub struct DevicesArgs {
    /// Probe these ports (any serial device or pty) instead of listing the system's.
    pub paths: Vec<String>,
    /// Print JSON (an array, one object per port) instead of text.
    #[arg(long)]
    pub json: bool,
    /// How long each board has to answer the handshake (s).
    #[arg(long, default_value_t = 1.0, value_parser = cli_support::seconds::positive())]
    pub timeout: f64,
}

/// What a port is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PortType {
    /// A USB serial port (a Teensy's USB CDC port: `/dev/ttyACM*`).
    Usb,
    /// A PCI serial card.
    Pci,
    /// Bluetooth RFCOMM.
    Bluetooth,
    /// A pseudo-terminal (`haptics virtual-board`, socat).
    Pty,
    /// Anything else (on-board UART, unknown).
    Other,
}

impl PortType {
    /// `usb`, `pci`, `bluetooth`, `pty`, `serial`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Usb => "usb",
            Self::Pci => "pci",
            Self::Bluetooth => "bluetooth",
            Self::Pty => "pty",
            Self::Other => "serial",
        }
    }
}

/// Why a port shows no board.
#[derive(Debug)]
pub enum ProbeError {
    /// The port could not be opened.
    Open(OpenError),
    /// It opened but the handshake failed.
    Connect(ConnectError),
}

impl fmt::Display for ProbeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Open(e) => write!(f, "{e}"),
            Self::Connect(e) => write!(f, "{e}"),
        }
    }
}

/// The outcome of probing one port.
#[derive(Debug)]
pub enum Probe {
    /// A board answered.
    Board {
        /// Its identity.
        hello: DeviceHello,
        /// The version both sides speak.
        protocol: ProtocolVersion,
    },
    /// No board: why.
    Failed(ProbeError),
    /// Not probed (not a USB port and not named on the command line).
    NotProbed,
}

/// One port of the listing.
#[derive(Debug)]
pub struct PortReport {
    /// The port's path.
    pub path: String,
    /// What kind of port.
    pub port_type: PortType,
    /// Its USB identity, for a USB port.
    pub usb: Option<UsbIdentity>,
    /// What answered.
    pub probe: Probe,
}

/// Opens `path` and handshakes, waiting at most `timeout` for the answer.
pub fn probe(path: &str, timeout: Duration) -> Probe {
    let mut link = match SerialLink::open(path) {
        Ok(link) => link,
        Err(e) => return Probe::Failed(ProbeError::Open(e)),
    };
    match connect(&mut link, None, timeout) {
        Ok(c) => Probe::Board {
            hello: c.hello,
            protocol: c.protocol,
        },
        Err(e) => Probe::Failed(ProbeError::Connect(e)),
    }
}

/// The type of a port named by path: USB if sysfs says so, a pty under `/dev/pts`.
fn type_of(path: &str) -> (PortType, Option<UsbIdentity>) {
    if let Some(usb) = usb_identity(path) {
        return (PortType::Usb, Some(usb));
    }
    let real = std::fs::canonicalize(path).unwrap_or_else(|_| path.into());
    if real.starts_with("/dev/pts") {
        (PortType::Pty, None)
    } else {
        (PortType::Other, None)
    }
}

/// Probes `paths`, or with none, lists the system's ports and probes the USB ones; the
/// probes run in parallel.
pub fn list(paths: &[String], timeout: Duration) -> Vec<PortReport> {
    let ports: Vec<(String, PortType, Option<UsbIdentity>, bool)> = if paths.is_empty() {
        system_ports()
            .into_iter()
            .map(|p| {
                let (t, usb) = match p.port_type {
                    SerialPortType::UsbPort(u) => (PortType::Usb, Some(UsbIdentity::from(u))),
                    SerialPortType::PciPort => (PortType::Pci, None),
                    SerialPortType::BluetoothPort => (PortType::Bluetooth, None),
                    SerialPortType::Unknown => (PortType::Other, None),
                };
                let probe = t == PortType::Usb;
                (p.port_name, t, usb, probe)
            })
            .collect()
    } else {
        paths
            .iter()
            .map(|p| {
                let (t, usb) = type_of(p);
                (p.clone(), t, usb, true)
            })
            .collect()
    };
    std::thread::scope(|scope| {
        let handles: Vec<_> = ports
            .into_iter()
            .map(|(path, port_type, usb, wanted)| {
                scope.spawn(move || {
                    let probe = if wanted {
                        probe(&path, timeout)
                    } else {
                        Probe::NotProbed
                    };
                    PortReport {
                        path,
                        port_type,
                        usb,
                        probe,
                    }
                })
            })
            .collect();
        handles.into_iter().filter_map(|h| h.join().ok()).collect()
    })
}

fn hex16(id: u64) -> String {
    format!("{id:#018x}")
}

/// One line per port.
pub fn to_text(reports: &[PortReport]) -> String {
    if reports.is_empty() {
        return "no serial ports found (a board on USB shows up as /dev/ttyACM*; a virtual one: `haptics virtual-board omni`)\n".into();
    }
    let mut out = String::new();
    for r in reports {
        let mut port = r.port_type.name().to_owned();
        if let Some(u) = &r.usb {
            port.push_str(&format!(" {:04x}:{:04x}", u.vid, u.pid));
            if let Some(s) = &u.serial_number {
                port.push_str(&format!(" serial {s}"));
            }
            if let Some(p) = &u.product {
                port.push_str(&format!(" \"{p}\""));
            }
        }
        let what = match &r.probe {
            Probe::Board { hello, protocol } => format!(
                "{} (hardware revision {}), firmware {}.{}.{}, protocol {}{}, board id {}{}",
                kind_name(hello.kind),
                hello.hardware_revision,
                hello.firmware.major,
                hello.firmware.minor,
                hello.firmware.patch,
                hello.protocol,
                if *protocol == hello.protocol {
                    String::new()
                } else {
                    format!(" (spoken: {protocol})")
                },
                hex16(hello.device_id),
                if hello.simulated { ", simulated" } else { "" }
            ),
            Probe::Failed(e) => format!("no board: {e}"),
            Probe::NotProbed => "not probed (not a USB port; name it to probe it)".into(),
        };
        out.push_str(&format!("{}  [{port}]  {what}\n", r.path));
    }
    out
}

/// One JSON object per port.
pub fn to_json(reports: &[PortReport]) -> serde_json::Value {
    let ports: Vec<serde_json::Value> = reports
        .iter()
        .map(|r| {
            let usb = r.usb.as_ref().map(|u| {
                serde_json::json!({
                    "vid": format!("{:04x}", u.vid),
                    "pid": format!("{:04x}", u.pid),
                    "serial_number": u.serial_number,
                    "manufacturer": u.manufacturer,
                    "product": u.product,
                })
            });
            let (board, error, probed) = match &r.probe {
                Probe::Board { hello, protocol } => (
                    Some(serde_json::json!({
                        "kind": kind_name(hello.kind),
                        "hardware_revision": hello.hardware_revision,
                        "firmware": format!(
                            "{}.{}.{}",
                            hello.firmware.major, hello.firmware.minor, hello.firmware.patch
                        ),
                        "protocol": hello.protocol.to_string(),
                        "common_protocol": protocol.to_string(),
                        "device_id": hex16(hello.device_id),
                        "simulated": hello.simulated,
                    })),
                    None,
                    true,
                ),
                Probe::Failed(e) => (None, Some(e.to_string()), true),
                Probe::NotProbed => (None, None, false),
            };
            serde_json::json!({
                "path": r.path,
                "type": r.port_type.name(),
                "usb": usb,
                "probed": probed,
                "board": board,
                "error": error,
            })
        })
        .collect();
    serde_json::Value::Array(ports)
}

/// What `haptics devices` prints, and the error (a bad flag, or a port named on the command
/// line that shows no board).
#[derive(Debug)]
pub struct DevicesOutcome {
    /// For stdout.
    pub stdout: String,
    /// For stderr, with its exit status.
    pub error: Option<crate::error::HapticsError>,
}

/// `haptics devices`.
pub fn run_cli(args: &DevicesArgs) -> DevicesOutcome {
    if !(args.timeout.is_finite() && args.timeout > 0.0 && args.timeout <= 600.0) {
        return DevicesOutcome {
            stdout: String::new(),
            error: Some(crate::error::HapticsError::Usage(format!(
                "--timeout {}: must be a positive number of seconds (at most 600)",
                args.timeout
            ))),
        };
    }
    let reports = list(&args.paths, Duration::from_secs_f64(args.timeout));
    let stdout = if args.json {
        format!("{:#}\n", to_json(&reports))
    } else {
        to_text(&reports)
    };
    let failures: Vec<(String, ProbeError)> = if args.paths.is_empty() {
        Vec::new()
    } else {
        reports
            .into_iter()
            .filter_map(|r| match r.probe {
                Probe::Failed(e) => Some((r.path, e)),
                _ => None,
            })
            .collect()
    };
    DevicesOutcome {
        stdout,
        error: (!failures.is_empty()).then_some(crate::error::HapticsError::Devices(failures)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_path_is_reported_not_found() {
        let out = run_cli(&DevicesArgs {
            paths: vec!["/dev/nonexistent-haptics".into()],
            json: false,
            timeout: 0.2,
        });
        assert!(
            out.stdout
                .contains("/dev/nonexistent-haptics  [serial]  no board: ")
        );
        assert!(out.error.unwrap().to_string().contains("no such port"));
    }

    #[test]
    fn a_silent_pty_is_no_answer_and_json_says_so() {
        let (_master, slave) = serialport::TTYPort::pair().unwrap();
        let path = serialport::SerialPort::name(&slave).unwrap();
        let out = run_cli(&DevicesArgs {
            paths: vec![path.clone()],
            json: true,
            timeout: 0.3,
        });
        let v: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
        assert_eq!(v[0]["path"], path.as_str());
        assert_eq!(v[0]["type"], "pty");
        assert!(v[0]["board"].is_null());
        let e = v[0]["error"].as_str().unwrap();
        assert!(e.contains("no answer") && e.contains("0.3 s"), "{e}");
        assert!(out.error.is_some());
    }

    #[test]
    fn the_listing_never_fails() {
        // Whatever this machine has (maybe nothing): no panic, one line per port or a hint.
        let out = run_cli(&DevicesArgs {
            paths: vec![],
            json: false,
            timeout: 0.2,
        });
        assert!(out.error.is_none());
        assert!(!out.stdout.is_empty());
    }
}
