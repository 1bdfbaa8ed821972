//! The firmware version both binaries report in their `DeviceHello`.

use protocol::SoftwareVersion;

/// This build's version, from Cargo.toml.
pub const FIRMWARE_VERSION: SoftwareVersion = SoftwareVersion {
    major: parse_u16(env!("CARGO_PKG_VERSION_MAJOR")),
    minor: parse_u16(env!("CARGO_PKG_VERSION_MINOR")),
    patch: parse_u16(env!("CARGO_PKG_VERSION_PATCH")),
};

/// Decimal string to u16 at compile time.
const fn parse_u16(s: &str) -> u16 {
    let b = s.as_bytes();
    let mut i = 0;
    let mut v: u16 = 0;
    while i < b.len() {
        assert!(b[i].is_ascii_digit());
        v = v * 10 + (b[i] - b'0') as u16;
        i += 1;
    }
    v
}
