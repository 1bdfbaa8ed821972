//! The host end of the MagPen link against the virtual board: handshake and homing, parking,
//! a watchdog trip cleared by the session rules, corrupted bytes counted and skipped, the safe
//! state on drop.

use std::time::Instant;

use board::{Link, LinkError, StageSession, SteppedLink, VirtualBoard};
use nalgebra::Vector2;
use protocol::device::Fault;
use sim::VirtualMagPen;

fn magpen() -> VirtualMagPen {
    VirtualMagPen::new(firmware::magpen::StageConfig::magpen(), [0.01, 0.008]).unwrap()
}

fn board() -> StageSession<SteppedLink<VirtualMagPen>> {
    StageSession::new(SteppedLink::manual(magpen()))
}

fn wait(link: &mut SteppedLink<VirtualMagPen>) {
    link.advance(10_000);
}

#[test]
fn homes_parks_survives_a_watchdog_trip_and_moves_again() {
    let mut s = board();
    let homed = s.connect(&mut wait, 2_000).unwrap();
    assert!(homed.homed);
    let target = Vector2::new(0.05, 0.04);
    let parked = s.park(target, &mut wait, 2_000).unwrap();
    assert!((parked.position - target).norm() < 1e-4);
    let trips_before = s.counters().watchdog_trips;
    // The host goes silent for 80 ms: the board trips its watchdog.
    s.link_mut().advance(80_000);
    s.poll().unwrap();
    let fault = s.last_fault().expect("a watchdog fault");
    assert!(matches!(fault.fault, Fault::Watchdog { .. }), "{fault:?}");
    assert_eq!(s.counters().watchdog_trips, trips_before + 1);
    // The session cleared it: the board takes set-points again.
    let next = Vector2::new(0.07, 0.05);
    let moved = s.park(next, &mut wait, 2_000).unwrap();
    assert!((moved.position - next).norm() < 1e-4);
    assert_eq!(
        s.counters().watchdog_trips,
        trips_before + 1,
        "counted once"
    );
    assert_eq!(s.counters().bad_frames, 0);
}

/// The virtual MagPen with a byte flipped in every third read.
struct Noisy(VirtualMagPen, u64);

impl Link for Noisy {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.0.write_bytes(bytes);
        Ok(())
    }
    fn receive(&mut self, out: &mut Vec<u8>, _deadline: Instant) -> Result<(), LinkError> {
        let start = out.len();
        self.0.read_bytes(out);
        self.1 += 1;
        if self.1.is_multiple_of(3) && out.len() > start + 4 {
            out[start + 2] ^= 0x5A;
        }
        Ok(())
    }
    fn name(&self) -> String {
        "noisy".into()
    }
}

#[test]
fn corrupted_bytes_are_counted_and_skipped() {
    let mut s = StageSession::new(Noisy(magpen(), 0));
    let st = s.connect(&mut |d| d.0.advance(10_000), 2_000).unwrap();
    assert!(st.homed);
    let c = s.counters();
    assert!(c.bad_frames > 0, "{c:?}");
    assert!(c.frames > c.bad_frames, "{c:?}");
    let commands = c.commands;
    s.command(Vector2::new(0.03, 0.03), Vector2::zeros(), 0.2)
        .unwrap();
    assert_eq!(s.counters().commands, commands + 1);
}

#[test]
fn a_non_finite_command_holds_the_stage_with_the_magnet_off() {
    let mut s = board();
    s.connect(&mut wait, 2_000).unwrap();
    let target = Vector2::new(0.05, 0.04);
    s.park(target, &mut wait, 2_000).unwrap();
    s.command(target + Vector2::new(0.01, 0.0), Vector2::zeros(), 0.5)
        .unwrap();
    s.command(Vector2::new(f64::NAN, 0.0), Vector2::zeros(), 0.5)
        .unwrap();
    for _ in 0..50 {
        wait(s.link_mut());
        s.poll().unwrap();
    }
    let st = s.stage().unwrap();
    assert!(st.intensity == 0.0, "{st:?}");
    assert!(st.position.iter().all(|v| v.is_finite()), "{st:?}");
}

#[test]
fn dropping_the_session_switches_the_magnet_off() {
    // Keep the board past the session: the session borrows it.
    let mut link = SteppedLink::manual(magpen());
    {
        let mut s2 = StageSession::new(&mut link);
        s2.connect(&mut |l| l.advance(10_000), 2_000).unwrap();
        s2.park(Vector2::new(0.05, 0.04), &mut |l| l.advance(10_000), 2_000)
            .unwrap();
        s2.command(Vector2::new(0.05, 0.04), Vector2::zeros(), 0.6)
            .unwrap();
        for _ in 0..5 {
            s2.link_mut().advance(10_000);
            s2.poll().unwrap();
        }
        assert!(s2.stage().unwrap().intensity > 0.0);
    }
    let mut after = StageSession::new(&mut link);
    for _ in 0..5 {
        after.link_mut().advance(10_000);
        after.poll().unwrap();
    }
    assert_eq!(after.stage().unwrap().intensity, 0.0);
}
