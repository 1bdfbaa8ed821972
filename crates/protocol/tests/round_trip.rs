//! Every message survives encode → decode, bit for bit, and fits `MAX_FRAME_LEN`.

mod common;

use common::*;
use postcard::experimental::max_size::MaxSize;
use proptest::prelude::*;
use protocol::host::CoilCurrents;
use protocol::{
    Config, DeviceConfig, DeviceMessage, HostMessage, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, MagDataRate,
    MagRange, Message, OmniConfig, StreamDecoder, decode, decode_in_place,
};

fn round_trip<M: Message + PartialEq + std::fmt::Debug>(m: &M) {
    let wire = encoded(m);
    assert!(wire.len() <= MAX_FRAME_LEN, "{} bytes", wire.len());
    assert_eq!(wire.last(), Some(&0));
    assert_eq!(wire.iter().filter(|&&b| b == 0).count(), 1, "one delimiter");
    assert_eq!(decode::<M>(&wire).as_ref(), Ok(m));
    assert_eq!(decode::<M>(&wire[..wire.len() - 1]).as_ref(), Ok(m));
    let mut copy = wire.clone();
    assert_eq!(decode_in_place::<M>(&mut copy).as_ref(), Ok(m));
    let mut stream = StreamDecoder::<M>::new();
    let got: Vec<_> = stream.feed(&wire).collect();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].as_ref(), Ok(m));
    assert_eq!(stream.buffered(), 0);
    // The frame follows the documented layout byte for byte.
    let v = protocol::PROTOCOL_VERSION;
    let raw = raw_frame(v.major, v.minor, M::DIRECTION.tag(), &payload(m));
    assert_eq!(wire, common::wire(&raw));
}

#[test]
fn every_device_message_variant_round_trips() {
    let samples = device_samples();
    let mut seen = [false; DEVICE_VARIANTS];
    let mut faults = [false; FAULT_VARIANTS];
    for m in &samples {
        round_trip(m);
        seen[device_variant(m)] = true;
        if let DeviceMessage::Fault(r) = m {
            faults[fault_variant(&r.fault)] = true;
        }
    }
    assert!(
        seen.iter().all(|&s| s),
        "variants without a sample: {seen:?}"
    );
    assert!(
        faults.iter().all(|&s| s),
        "faults without a sample: {faults:?}"
    );
}

#[test]
fn every_host_message_variant_round_trips() {
    let mut seen = [false; HOST_VARIANTS];
    for m in &host_samples() {
        round_trip(m);
        seen[host_variant(m)] = true;
    }
    assert!(
        seen.iter().all(|&s| s),
        "variants without a sample: {seen:?}"
    );
}

#[test]
fn every_range_and_data_rate_round_trips() {
    let ranges = [
        MagRange::Gauss4,
        MagRange::Gauss8,
        MagRange::Gauss12,
        MagRange::Gauss16,
    ];
    let rates = [
        MagDataRate::Hz0_625,
        MagDataRate::Hz1_25,
        MagDataRate::Hz2_5,
        MagDataRate::Hz5,
        MagDataRate::Hz10,
        MagDataRate::Hz20,
        MagDataRate::Hz40,
        MagDataRate::Hz80,
        MagDataRate::Fast155,
        MagDataRate::Fast300,
        MagDataRate::Fast560,
        MagDataRate::Fast1000,
    ];
    let mut encodings = std::collections::BTreeSet::new();
    for mag_range in ranges {
        for mag_data_rate in rates {
            let m = HostMessage::Configure(Config {
                watchdog_timeout_us: 1,
                status_period_ms: 1,
                device: DeviceConfig::Omni(OmniConfig {
                    mag_range,
                    mag_data_rate,
                    current_limit: 1.0,
                    max_coil_temperature: 50.0,
                }),
            });
            round_trip(&m);
            encodings.insert(encoded(&m));
        }
    }
    assert_eq!(
        encodings.len(),
        ranges.len() * rates.len(),
        "distinct encodings"
    );
}

#[test]
fn max_frame_len_is_the_worst_case_exactly() {
    // The largest device message fills MAX_FRAME_LEN to the byte, the largest host message
    // its own bound: MaxSize is neither too small (overflow) nor loose.
    let worst = worst_case_omni_frame();
    assert_eq!(payload(&worst).len(), DeviceMessage::POSTCARD_MAX_SIZE);
    assert_eq!(payload(&worst).len(), MAX_PAYLOAD_LEN);
    assert_eq!(encoded(&worst).len(), MAX_FRAME_LEN);
    assert_eq!(MAX_FRAME_LEN, 128);
    let host = worst_case_stage_setpoint();
    assert_eq!(payload(&host).len(), HostMessage::POSTCARD_MAX_SIZE);
}

#[test]
fn nan_and_signed_zero_survive_bit_exactly() {
    let patterns = [
        0x7FC0_0000u32, // quiet NaN
        0xFFC0_1234,    // negative quiet NaN with payload
        0x7F80_0001,    // signalling NaN
        0x8000_0000,    // −0
        0x0000_0001,    // smallest subnormal
        0x7F80_0000,    // +∞
    ];
    for bits in patterns {
        let m = HostMessage::SetCoilCurrents(CoilCurrents {
            seq: bits,
            currents: [f32::from_bits(bits); 3],
        });
        let got: HostMessage = decode(&encoded(&m)).unwrap();
        let HostMessage::SetCoilCurrents(c) = got else {
            panic!("wrong variant {got:?}");
        };
        for x in c.currents {
            assert_eq!(x.to_bits(), bits, "{bits:#010x}");
        }
        // A NaN decodes, and validation is what stops it.
        assert_eq!(got.validate().is_ok(), f32::from_bits(bits).is_finite());
    }
}

/// True when `a` and `b` serialize to the same bytes (bitwise equality, NaNs included).
fn same_bits<T: serde::Serialize>(a: &T, b: &T) -> bool {
    payload(a) == payload(b)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_device_messages_round_trip(m in arb::<DeviceMessage>()) {
        let wire = encoded(&m);
        prop_assert!(wire.len() <= MAX_FRAME_LEN);
        prop_assert_eq!(wire.iter().position(|&b| b == 0), Some(wire.len() - 1));
        let got: DeviceMessage = decode(&wire).unwrap();
        prop_assert!(same_bits(&got, &m), "{:?} != {:?}", got, m);
        let has_nan = format!("{m:?}").contains("NaN");
        prop_assert!(got == m || has_nan);
    }

    #[test]
    fn arbitrary_host_messages_round_trip(m in arb::<HostMessage>()) {
        let wire = encoded(&m);
        prop_assert!(wire.len() <= MAX_FRAME_LEN);
        prop_assert_eq!(wire.iter().position(|&b| b == 0), Some(wire.len() - 1));
        let got: HostMessage = decode(&wire).unwrap();
        prop_assert!(same_bits(&got, &m), "{:?} != {:?}", got, m);
        let has_nan = format!("{m:?}").contains("NaN");
        prop_assert!(got == m || has_nan);
    }

    #[test]
    fn arbitrary_f32_bits_survive(bits in any::<[u32; 3]>(), seq in any::<u32>()) {
        let m = HostMessage::SetCoilCurrents(CoilCurrents {
            seq,
            currents: bits.map(f32::from_bits),
        });
        let got: HostMessage = decode(&encoded(&m)).unwrap();
        let HostMessage::SetCoilCurrents(c) = got else { panic!("{got:?}") };
        prop_assert_eq!(c.currents.map(f32::to_bits), bits);
        prop_assert_eq!(c.seq, seq);
    }
}

#[test]
fn the_arbitrary_strategy_reaches_every_variant() {
    // Guards the proptests above: they only prove something if every variant is generated.
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let (device, host) = (arb::<DeviceMessage>(), arb::<HostMessage>());
    let mut seen_device = [0usize; DEVICE_VARIANTS];
    let mut seen_host = [0usize; HOST_VARIANTS];
    let mut nan = 0;
    for _ in 0..2000 {
        let d = device.new_tree(&mut runner).unwrap().current();
        seen_device[device_variant(&d)] += 1;
        nan += usize::from(format!("{d:?}").contains("NaN"));
        let h = host.new_tree(&mut runner).unwrap().current();
        seen_host[host_variant(&h)] += 1;
    }
    assert!(seen_device.iter().all(|&n| n > 50), "{seen_device:?}");
    assert!(seen_host.iter().all(|&n| n > 50), "{seen_host:?}");
    assert!(nan > 10, "only {nan} messages with a NaN");
}
