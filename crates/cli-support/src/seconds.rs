//! Duration and rate flags, bounded once for every binary.
//!
//! A duration flag is a number of seconds in `[0, MAX_SECONDS]` (30 days): longer than any
//! run or study session, and small enough that every deadline computed from it (`Instant +
//! Duration`, a count of frames) is finite. Use the parsers as clap value parsers, so that a
//! value out of range is a usage error (exit 2) naming the flag:
//!
//! ```
//! use clap::Parser;
//! #[derive(Parser)]
//! struct Args {
//!     #[arg(long, value_parser = cli_support::seconds::positive())]
//!     duration: Option<f64>,
//! }
//! assert_eq!(Args::try_parse_from(["run", "--duration", "20"]).unwrap().duration, Some(20.0));
//! let refused = Args::try_parse_from(["run", "--duration", "1e19"]).err().unwrap();
//! assert_eq!(refused.exit_code(), 2);
//! assert!(refused.to_string().contains("30 days"));
//! let long = "9".repeat(100_000);
//! let refused = Args::try_parse_from(["run", "--duration", &long]).err().unwrap();
//! assert!(refused.to_string().len() < 300, "the value is quoted as an excerpt");
//! ```

use std::time::Duration;

/// The longest duration any flag accepts: 30 days, in seconds.
pub const MAX_SECONDS: f64 = 30.0 * 24.0 * 3600.0;

/// The highest rate any rate flag accepts (Hz): above the fastest loop of the workspace (the
/// 1 kHz sensor frames) by three orders of magnitude.
pub const MAX_RATE_HZ: f64 = 1e6;

fn number(text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .map_err(|_| format!("'{}' is not a number", crate::excerpt(text)))
}

fn in_range(text: &str, zero_allowed: bool) -> Result<f64, String> {
    let value = number(text)?;
    let low_ok = if zero_allowed {
        value >= 0.0
    } else {
        value > 0.0
    };
    if value.is_finite() && low_ok && value <= MAX_SECONDS {
        Ok(value)
    } else {
        let low = if zero_allowed { "[0" } else { "(0" };
        Err(format!(
            "{} s is out of range: a duration is in {low}, {MAX_SECONDS}] s (30 days)",
            crate::excerpt(text.trim())
        ))
    }
}

/// What a [`Bounded`] parser accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Range {
    NonNegativeSeconds,
    PositiveSeconds,
    RateHz,
}

/// A clap value parser for a bounded number: [`non_negative`], [`positive`] or [`rate_hz`].
/// Its error names the flag and quotes the value as an [`excerpt`](crate::excerpt) (clap's
/// own would quote it whole).
#[derive(Clone, Copy, Debug)]
pub struct Bounded(Range);

impl Bounded {
    /// The number `text` stands for, or why it is refused.
    pub fn check(&self, text: &str) -> Result<f64, String> {
        match self.0 {
            Range::NonNegativeSeconds => in_range(text, true),
            Range::PositiveSeconds => in_range(text, false),
            Range::RateHz => rate(text),
        }
    }
}

impl clap::builder::TypedValueParser for Bounded {
    type Value = f64;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<f64, clap::Error> {
        let text = value.to_string_lossy();
        self.check(&text).map_err(|why| {
            let flag = arg.map_or_else(|| "a value".to_string(), ToString::to_string);
            clap::Error::raw(
                clap::error::ErrorKind::ValueValidation,
                format!("invalid value for {flag}: {why}\n"),
            )
            .with_cmd(cmd)
        })
    }
}

/// A number of seconds in `[0, 30 days]` (clap value parser).
#[must_use]
pub const fn non_negative() -> Bounded {
    Bounded(Range::NonNegativeSeconds)
}

/// A number of seconds in `(0, 30 days]` (clap value parser).
#[must_use]
pub const fn positive() -> Bounded {
    Bounded(Range::PositiveSeconds)
}

/// A rate in `(0, MAX_RATE_HZ]` Hz (clap value parser).
#[must_use]
pub const fn rate_hz() -> Bounded {
    Bounded(Range::RateHz)
}

fn rate(text: &str) -> Result<f64, String> {
    let value = number(text)?;
    if value.is_finite() && value > 0.0 && value <= MAX_RATE_HZ {
        Ok(value)
    } else {
        Err(format!(
            "{} Hz is out of range: a rate is in (0, {MAX_RATE_HZ}] Hz",
            crate::excerpt(text.trim())
        ))
    }
}

/// `seconds` as a [`Duration`], saturating: negative or NaN is zero, beyond [`MAX_SECONDS`]
/// is [`MAX_SECONDS`]. For values that came through the parsers above this is exact; it
/// exists so that no arithmetic on a flag can panic (`Duration::from_secs_f64` does on
/// overflow).
#[must_use]
pub fn duration(seconds: f64) -> Duration {
    if seconds.is_nan() || seconds <= 0.0 {
        Duration::ZERO
    } else {
        Duration::from_secs_f64(seconds.min(MAX_SECONDS))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn positive(text: &str) -> Result<f64, String> {
        super::positive().check(text)
    }

    fn non_negative(text: &str) -> Result<f64, String> {
        super::non_negative().check(text)
    }

    fn rate_hz(text: &str) -> Result<f64, String> {
        super::rate_hz().check(text)
    }

    #[test]
    fn durations_are_bounded_to_thirty_days() {
        assert_eq!(positive("2.5"), Ok(2.5));
        assert_eq!(non_negative("0"), Ok(0.0));
        assert_eq!(positive(&MAX_SECONDS.to_string()), Ok(MAX_SECONDS));
        for bad in ["0", "-1", "1e19", "1e300", "inf", "NaN", "2592000.5"] {
            let e = positive(bad).unwrap_err();
            assert!(e.contains("out of range"), "{bad}: {e}");
        }
        assert!(non_negative("-0.1").is_err());
        assert!(positive("ten").unwrap_err().contains("not a number"));
    }

    #[test]
    fn a_long_bad_number_is_quoted_as_an_excerpt() {
        for text in ["x".repeat(100_000), format!("1{}", "0".repeat(400))] {
            let e = positive(&text).unwrap_err();
            assert!(e.len() < 200, "{e}");
        }
        assert!(
            positive("1e300")
                .unwrap_err()
                .starts_with("1e300 s is out of range")
        );
    }

    #[test]
    fn rates_are_bounded() {
        assert_eq!(rate_hz("1000"), Ok(1000.0));
        for bad in ["0", "-5", "1e300", "inf"] {
            assert!(rate_hz(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn durations_saturate_instead_of_panicking() {
        assert_eq!(duration(f64::NAN), Duration::ZERO);
        assert_eq!(duration(-3.0), Duration::ZERO);
        assert_eq!(duration(1e300), Duration::from_secs_f64(MAX_SECONDS));
        assert_eq!(duration(0.25), Duration::from_millis(250));
    }
}
