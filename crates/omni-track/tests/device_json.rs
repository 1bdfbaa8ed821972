//! `io::device_to_json`: what it writes, `io::parse_device` reads back, field by field.

mod common;

use nalgebra::{Matrix3, Rotation3, Vector3};
use omni_track::Device;
use omni_track::io::{device_to_json, parse_device};

/// A device with every field away from its default: rotated sensors, coil maps, backgrounds,
/// one noise for all sensors, and all scalar settings changed.
fn everything_set() -> Device<f64> {
    let mut dev = common::device();
    let mut rng = common::Rng::new(7);
    for (i, s) in dev.sensors_mut().iter_mut().enumerate() {
        s.position += Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 1e-4;
        s.rotation = *Rotation3::new(rng.unit() * 0.05 * (i as f64 + 1.0)).matrix();
        s.background += Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 1e-6;
        s.coil_map += Matrix3::from_fn(|_, _| rng.normal() * 1e-6);
        s.noise = Vector3::new(0.31e-6, 0.33e-6, 0.4e-6);
    }
    dev.tool_moment = 1.234_567_890_123;
    dev.full_scale = 1.2e-3;
    dev.core_polarizability = 33.75;
    dev.coil_map_error = 2e-3;
    dev.model_error = 3e-3;
    dev.model_error_length = 4e-3;
    dev
}

#[test]
fn a_written_device_reads_back_field_by_field() {
    let dev = everything_set();
    let text = device_to_json(&dev);
    let back = parse_device(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(back.len(), dev.len());
    for (i, (a, b)) in dev.sensors().iter().zip(back.sensors()).enumerate() {
        assert_eq!(a.position, b.position, "sensor {i} position");
        assert_eq!(a.rotation, b.rotation, "sensor {i} rotation");
        assert_eq!(a.coil_map, b.coil_map, "sensor {i} coil map");
        assert_eq!(a.background, b.background, "sensor {i} background");
        assert_eq!(a.noise, b.noise, "sensor {i} noise");
    }
    assert_eq!(back.tool_moment, dev.tool_moment);
    assert_eq!(back.full_scale, dev.full_scale);
    assert_eq!(back.core_polarizability, dev.core_polarizability);
    assert_eq!(back.coil_map_error, dev.coil_map_error);
    assert_eq!(back.model_error, dev.model_error);
    assert_eq!(back.model_error_length, dev.model_error_length);
    // Nothing was lost on the way: the whole device is equal.
    assert_eq!(back, dev);
    // And writing it again gives the same text.
    assert_eq!(device_to_json(&back), text);
}

#[test]
fn the_text_is_pretty_json_with_the_documented_fields() {
    let dev = everything_set();
    let text = device_to_json(&dev);
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    let o = value.as_object().unwrap();
    for key in [
        "sensors",
        "tool_moment",
        "coil_field_map",
        "background",
        "noise",
        "full_scale",
        "core_polarizability",
        "coil_map_error",
        "model_error",
        "model_error_length",
    ] {
        assert!(o.contains_key(key), "missing {key}");
    }
    assert_eq!(o["sensors"].as_array().unwrap().len(), 8);
    assert_eq!(o["sensors"][0]["rotation"].as_array().unwrap().len(), 9);
    // Row-major rotation, map rows = field axes.
    let r = dev.sensors()[3].rotation;
    assert_eq!(o["sensors"][3]["rotation"][1].as_f64().unwrap(), r[(0, 1)]);
    let g = dev.sensors()[2].coil_map;
    assert_eq!(o["coil_field_map"][2][1][0].as_f64().unwrap(), g[(1, 0)]);
    // One line per sensor, not one per number.
    assert!(text.lines().count() < 50, "{text}");
    assert!(text.ends_with("}\n"));
}

#[test]
fn per_sensor_noise_is_written_as_its_rms() {
    let mut dev = common::device();
    for (i, s) in dev.sensors_mut().iter_mut().enumerate() {
        let f = if i % 2 == 0 { 1.0 } else { 2.0 };
        s.noise = Vector3::new(0.3e-6, 0.4e-6, 0.5e-6) * f;
    }
    let back = parse_device(&device_to_json(&dev)).unwrap();
    let rms = (2.5f64).sqrt();
    for s in back.sensors() {
        let expected = Vector3::new(0.3e-6, 0.4e-6, 0.5e-6) * rms;
        assert!((s.noise - expected).amax() < 1e-15, "{}", s.noise);
    }
}

#[test]
fn a_plain_ring_round_trips() {
    // Identity rotations, no maps, no background.
    let dev = Device::ring(6, 0.05, -0.02, 1.0).unwrap();
    assert_eq!(parse_device(&device_to_json(&dev)).unwrap(), dev);
}

#[test]
fn the_error_types_are_core_errors_that_say_what_went_wrong() {
    fn message(e: &dyn core::error::Error) -> String {
        e.to_string()
    }
    let e = omni_track::TrackError::InvalidDevice("no sensors");
    assert_eq!(message(&e), "invalid device: no sensors");
    let row = omni_track::io::RowError {
        line: 7,
        message: "expected 25 values, found 3".into(),
    };
    assert_eq!(message(&row), "line 7: expected 25 values, found 3");
}
