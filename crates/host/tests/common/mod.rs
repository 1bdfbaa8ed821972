//! Shared by the tests that run `haptics --record` in a child process: waiting on what the
//! recording holds instead of sleeping for a time that a loaded machine may not honour.

use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

/// Messages on `topic` in the chunks of the recording at `path` that are closed so far (the
/// file may still be written: a partial last chunk ends the count); 0 while it has none.
pub fn recorded(path: &Path, topic: &str) -> usize {
    let Ok(bytes) = std::fs::read(path) else {
        return 0;
    };
    let options = enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic);
    let Ok(stream) = mcap::read::MessageStream::new_with_options(&bytes, options) else {
        return 0;
    };
    stream
        .map_while(Result::ok)
        .filter(|m| m.channel.topic == topic)
        .count()
}

/// Waits until `child`'s recording at `path` holds at least `at_least` messages on `topic`.
/// Panics if the child ends first, or after `patience` (a hang, not a slow machine).
pub fn wait_until_recorded(
    child: &mut Child,
    path: &Path,
    topic: &str,
    at_least: usize,
    patience: Duration,
) {
    let deadline = Instant::now() + patience;
    loop {
        let n = recorded(path, topic);
        if n >= at_least {
            return;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the recorder ended ({status}) with {n} {topic} messages of {at_least}");
        }
        assert!(
            Instant::now() < deadline,
            "{n} {topic} messages of {at_least} recorded after {patience:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
