//! Polyline CSV input and file loading.

use mpcc::path::{MAX_FILE_BYTES, Path, PathError};
use nalgebra::Vector2;

fn csv_line(err: PathError) -> usize {
    match err {
        PathError::Csv { line, .. } => line,
        other => panic!("expected a CSV error, got {other:?}"),
    }
}

#[test]
fn header_comments_and_blank_lines_are_accepted() {
    let text = "\u{feff}# a ruler\nx,y\n\n0.01, 0.02   # start\n0.11,0.02\r\n\n# end\n";
    let path = Path::from_csv(text).unwrap();
    assert!(!path.is_closed());
    assert!((path.length() - 0.10).abs() < 1e-12);
    assert!((path.start() - Vector2::new(0.01, 0.02)).norm() < 1e-15);
    assert!((path.end() - Vector2::new(0.11, 0.02)).norm() < 1e-15);
    // Semicolons and whitespace as separators.
    let semi = Path::from_csv("0;0\n0.1;0\n").unwrap();
    let ws = Path::from_csv("0 0\n0.1\t0\n").unwrap();
    assert!((semi.length() - 0.1).abs() < 1e-12 && (ws.length() - 0.1).abs() < 1e-12);
}

#[test]
fn a_repeated_first_point_closes_the_path() {
    let path = Path::from_csv("0,0\n0.05,0\n0.05,0.05\n0,0.05\n0,0\n").unwrap();
    assert!(path.is_closed());
    assert!((path.length() - 0.2).abs() < 1e-3);
    let open = Path::from_csv("0,0\n0.05,0\n0.05,0.05\n0,0.05\n").unwrap();
    assert!(!open.is_closed());
    assert!((open.length() - 0.15).abs() < 1e-3);
}

#[test]
fn a_bad_number_names_its_line() {
    let err = Path::from_csv("x,y\n0,0\n# c\n0.1,abc\n0.2,0\n").unwrap_err();
    assert!(err.to_string().contains("line 4"), "{err}");
    assert!(err.to_string().contains("abc"), "{err}");
    assert_eq!(csv_line(err), 4);
    // The first row is a header only when it has no number at all.
    assert_eq!(csv_line(Path::from_csv("1,y\n0,0\n").unwrap_err()), 1);
    assert_eq!(csv_line(Path::from_csv("0,0\n0.1\n").unwrap_err()), 2);
    assert_eq!(csv_line(Path::from_csv("0,0\n0.1,0,0\n").unwrap_err()), 2);
}

#[test]
fn non_finite_numbers_are_rejected_with_their_line() {
    for bad in ["NaN", "inf", "-infinity", "1e999"] {
        let err = Path::from_csv(&format!("0,0\n0.1,{bad}\n")).unwrap_err();
        assert_eq!(csv_line(err.clone()), 2, "{bad}: {err}");
        assert!(err.to_string().contains("finite"), "{err}");
    }
}

#[test]
fn too_few_points() {
    assert_eq!(
        Path::from_csv("").unwrap_err(),
        PathError::TooFewPoints {
            found: 0,
            needed: 2
        }
    );
    assert_eq!(
        Path::from_csv("x,y\n# nothing\n").unwrap_err(),
        PathError::TooFewPoints {
            found: 0,
            needed: 2
        }
    );
    assert_eq!(
        Path::from_csv("0.1,0.1\n").unwrap_err(),
        PathError::TooFewPoints {
            found: 1,
            needed: 2
        }
    );
    // Consecutive duplicates count once.
    assert_eq!(
        Path::from_csv("0.1,0.1\n0.1,0.1\n").unwrap_err(),
        PathError::TooFewPoints {
            found: 1,
            needed: 2
        }
    );
}

#[test]
fn from_points_validates_and_drops_duplicates() {
    let a = Vector2::new(0.0, 0.0);
    let b = Vector2::new(0.1, 0.0);
    let path = Path::from_points(&[a, a, b, b, b], false).unwrap();
    assert!((path.length() - 0.1).abs() < 1e-12);
    assert_eq!(
        Path::from_points(&[a, Vector2::new(f64::NAN, 0.0)], false).unwrap_err(),
        PathError::NonFinite { index: 1 }
    );
    assert_eq!(
        Path::from_points(&[a, b, a], true).unwrap_err(),
        PathError::TooFewPoints {
            found: 2,
            needed: 3
        }
    );
}

#[test]
fn reversals_and_noise_are_typed_errors_not_bad_splines() {
    // Going back along the same line is a cusp: no unit-speed C¹ curve exists.
    let pts: Vec<_> = (0..6)
        .map(|k| Vector2::new(0.01 * (k % 2) as f64, 0.0))
        .collect();
    let err = Path::from_points(&pts, false).unwrap_err();
    assert!(matches!(err, PathError::Degenerate { .. }), "{err}");
    assert!(err.to_string().contains("doubles back"), "{err}");
    // A random walk of 20 000 half-millimetre steps turns ~3e4 rad in total.
    let mut s = 1u64;
    let mut rnd = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut p = Vector2::zeros();
    let walk: Vec<_> = (0..20_000)
        .map(|_| {
            p += Vector2::new(rnd(), rnd()) * 1e-3;
            p
        })
        .collect();
    let err = Path::from_points(&walk, false).unwrap_err();
    assert!(
        matches!(err, PathError::TooComplex { limit, knots } if knots > limit),
        "{err}"
    );
    // Coordinates beyond f64's range for lengths.
    let huge = [
        Vector2::new(0.0, 0.0),
        Vector2::new(1e300, 1e300),
        Vector2::new(-1e300, 1e300),
    ];
    assert!(matches!(
        Path::from_points(&huge, false).unwrap_err(),
        PathError::Degenerate { .. }
    ));
    // A 10 km "ruler" (millimetres mistaken for metres, say) is refused before allocating.
    let long = [Vector2::new(0.0, 0.0), Vector2::new(1e4, 0.0)];
    let err = Path::from_points(&long, false).unwrap_err();
    assert!(
        matches!(err, PathError::TooLarge { points, .. } if points > 9_000_000),
        "{err}"
    );
    assert!(err.to_string().contains("metres"));
}

#[test]
fn load_dispatches_on_the_extension_and_reports_io_errors() {
    let dir = std::env::temp_dir().join(format!("mpcc-path-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("ruler.CSV");
    std::fs::write(&csv, "x,y\n0,0\n0.1,0\n").unwrap();
    assert!((Path::load(&csv, 1e-3).unwrap().length() - 0.1).abs() < 1e-12);

    let svg = dir.join("ruler.svg");
    std::fs::write(&svg, r#"<svg><path d="M0 0 H100"/></svg>"#).unwrap();
    assert!((Path::load(&svg, 1e-3).unwrap().length() - 0.1).abs() < 1e-12);
    assert!(matches!(
        Path::load(&svg, 0.0),
        Err(PathError::InvalidArgument {
            name: "metres_per_unit",
            ..
        })
    ));

    let txt = dir.join("ruler.txt");
    std::fs::write(&txt, "0,0\n0.1,0\n").unwrap();
    let err = Path::load(&txt, 1e-3).unwrap_err();
    assert!(
        matches!(err, PathError::UnsupportedExtension { .. }),
        "{err}"
    );
    assert!(err.to_string().contains(".csv"));

    let missing = dir.join("missing.csv");
    match Path::load(&missing, 1e-3).unwrap_err() {
        PathError::Io { kind, path, .. } => {
            assert_eq!(kind, std::io::ErrorKind::NotFound);
            assert!(path.contains("missing.csv"));
        }
        other => panic!("{other:?}"),
    }

    let binary = dir.join("binary.csv");
    std::fs::write(&binary, b"0,0\n\xff\xfe\n").unwrap();
    assert_eq!(
        Path::load(&binary, 1e-3).unwrap_err(),
        PathError::NotUtf8 { offset: 4 }
    );

    let big = dir.join("big.csv");
    let file = std::fs::File::create(&big).unwrap();
    file.set_len(MAX_FILE_BYTES + 1).unwrap(); // sparse: no 16 MiB written
    assert!(matches!(
        Path::load(&big, 1e-3).unwrap_err(),
        PathError::FileTooLarge { bytes, .. } if bytes == MAX_FILE_BYTES + 1
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_huge_malformed_field_is_quoted_as_an_excerpt() {
    // A 1 MB "number" (the issue's was 50 MB): the message stays one short line.
    let huge = "9".repeat(1 << 20) + "x";
    for text in [
        format!("0,0\n{huge},0\n"),
        format!("0,0\n0,{huge}\n"),
        format!("0,0\n{huge}\n"),
    ] {
        let e = Path::from_csv(&text).unwrap_err().to_string();
        assert!(
            e.len() < 200,
            "{} bytes: {}",
            e.len(),
            &e[..200.min(e.len())]
        );
        assert!(e.contains("bytes)"), "{e}");
    }
}
