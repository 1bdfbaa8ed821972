//! `magpen-eval` from the outside: the JSON it promises, and typed errors for bad input.

use std::process::Command;

fn eval() -> Command {
    Command::new(env!("CARGO_BIN_EXE_magpen-eval"))
}

#[test]
fn writes_the_promised_figures_and_a_plot() {
    let dir = std::env::temp_dir().join(format!("magpen-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("out.json");
    let png = dir.join("out.png");
    let status = eval()
        .args([
            "--shape",
            "line",
            "--controller",
            "mpcc",
            "--user",
            "steady",
            "--seed",
            "4",
        ])
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&png)
        .status()
        .unwrap();
    assert!(status.success());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "pen_path_mm",
        "pen_setpoint_mm",
        "pen_magnet_mm",
        "progress",
        "solve_ms_median",
        "solve_ms_p99",
        "solve_failures",
    ] {
        assert!(
            v.get(key).is_some_and(|x| !x.is_null()),
            "missing {key}: {v}"
        );
    }
    assert!(v["progress"].as_f64().unwrap() > 0.97);
    assert_eq!(v["solve_failures"].as_u64(), Some(0));
    let png = std::fs::read(&png).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_svg_reference_is_accepted_and_centred_on_the_stage() {
    let dir = std::env::temp_dir().join(format!("magpen-eval-svg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("wave.svg");
    std::fs::write(
        &svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg"><path d="M 0 0 c 20 -30 40 30 60 0"/></svg>"#,
    )
    .unwrap();
    let out = eval()
        .arg("--path")
        .arg(&svg)
        .args(["--controller", "none"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["reference_length_mm"].as_f64().unwrap() > 60.0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_are_usage_errors_with_a_reason() {
    let cases: [(&[&str], &str); 6] = [
        (&["--shape", "blob"], "unknown shape"),
        (
            &["--shape", "circle", "--controller", "magic"],
            "unknown controller",
        ),
        (&["--shape", "circle", "--user", "sleepy"], "sleepy"),
        (&["--shape", "circle", "--seed=-1"], "--seed"),
        (&["--shape", "circle", "--svg-scale", "0"], "positive"),
        (&[], "--path"),
    ];
    for (args, expected) in cases {
        let out = eval().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}

#[test]
fn unreadable_references_are_runtime_failures_naming_the_problem() {
    let out = eval()
        .args(["--path", "/definitely/not/here.csv"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot read"), "{err}");
    // A CSV with a bad number names its line.
    let dir = std::env::temp_dir().join(format!("magpen-eval-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("bad.csv");
    std::fs::write(&csv, "x,y\n0.05,0.05\n0.06,zz\n").unwrap();
    let out = eval().arg("--path").arg(&csv).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("line 3"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn help_is_on_stdout_and_runs_nothing() {
    for bin in [
        env!("CARGO_BIN_EXE_magpen-eval"),
        env!("CARGO_BIN_EXE_magpen-experiments"),
    ] {
        let dir = std::env::temp_dir().join(format!("magpen-help-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = Command::new(bin)
            .arg("--help")
            .current_dir(&dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0), "{bin}");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Usage:"), "{bin}: {text}");
        assert!(out.stderr.is_empty(), "{bin}");
        // `magpen-experiments --help` once made a directory named `--help` and ran.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "{bin}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn too_few_participants_is_a_usage_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_magpen-experiments"))
        .args(["/tmp/never-made-by-this-test", "--participants", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(!std::path::Path::new("/tmp/never-made-by-this-test").exists());
}

/// No output flag of `magpen-eval` ever writes its `--path` input (path, symlink, hard link;
/// with `--force` too).
#[test]
fn no_output_flag_ever_writes_the_reference() {
    use cli_support::testing::{Input, SameFileCase, check_same_file_refused};
    let dir = tempfile::tempdir().unwrap();
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_magpen-eval"));
    let case = SameFileCase {
        bin,
        base: &["--controller", "none"],
        inputs: &[Input::flag("--path")],
        outputs: &["--json", "--plot", "--trace"],
    };
    assert_eq!(check_same_file_refused(&case, dir.path()), 18);
}

#[test]
fn existing_outputs_are_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("out.json");
    std::fs::write(&json, "an earlier run").unwrap();
    let run = |force: bool| {
        let mut c = eval();
        c.args(["--shape", "line", "--controller", "none", "--json"])
            .arg(&json);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    let out = run(false);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists; pass --force"));
    assert_eq!(std::fs::read_to_string(&json).unwrap(), "an earlier run");
    assert!(run(true).status.success());
    assert!(
        std::fs::read_to_string(&json)
            .unwrap()
            .contains("pen_path_mm")
    );
}

#[test]
fn an_experiments_directory_with_results_is_kept_without_force() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("matrix.md"), "an earlier run").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_magpen-experiments"))
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists; pass --force"));
    assert_eq!(
        std::fs::read_to_string(dir.path().join("matrix.md")).unwrap(),
        "an earlier run"
    );
}
