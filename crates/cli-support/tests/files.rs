//! The output rules of `cli_support::files`, each on real files in a temporary directory.

use std::fs;
use std::io::Write;
use std::path::Path;

use cli_support::files::{
    FileError, FilePlan, OutputFile, open_input, partial_path, read_input, write_output,
};

fn plan(overwrite: bool, input: &Path, output: &Path) -> Result<(), FileError> {
    FilePlan::new(overwrite)
        .input("--in", input)
        .output("--out", output)
        .check()
}

#[test]
fn an_output_that_is_an_input_is_refused_even_with_force_through_links() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("frames.csv");
    fs::write(&input, "keep me").unwrap();
    let symlink = dir.path().join("link.csv");
    std::os::unix::fs::symlink(&input, &symlink).unwrap();
    let hard = dir.path().join("hard.csv");
    fs::hard_link(&input, &hard).unwrap();
    let dotted = dir.path().join(".").join("frames.csv");
    for output in [&input, &symlink, &hard, &dotted] {
        for force in [false, true] {
            let e = plan(force, &input, output).unwrap_err();
            assert!(matches!(e, FileError::SameFile { .. }), "{output:?}: {e}");
            assert!(e.is_usage());
            assert!(e.to_string().contains("--in"), "{e}");
        }
    }
    assert_eq!(fs::read_to_string(&input).unwrap(), "keep me");
}

#[test]
fn an_existing_output_is_refused_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let output = dir.path().join("out");
    fs::write(&input, "i").unwrap();
    fs::write(&output, "previous").unwrap();
    let e = plan(false, &input, &output).unwrap_err();
    assert!(matches!(e, FileError::Exists { .. }), "{e}");
    assert!(e.to_string().contains("--force"), "{e}");
    plan(true, &input, &output).unwrap();
    // The same through the writer, which checks again.
    assert!(matches!(
        write_output("--out", &output, false, b"new"),
        Err(FileError::Exists { .. })
    ));
    assert_eq!(fs::read_to_string(&output).unwrap(), "previous");
    write_output("--out", &output, true, b"new").unwrap();
    assert_eq!(fs::read_to_string(&output).unwrap(), "new");
    assert!(!partial_path(&output).exists());
}

#[test]
fn two_outputs_on_one_file_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.csv");
    let e = FilePlan::new(true)
        .output("--poses", a.as_path())
        .output("--record", dir.path().join(".").join("a.csv").as_path())
        .check()
        .unwrap_err();
    assert!(matches!(e, FileError::TwoOutputs { .. }), "{e}");
}

#[test]
fn a_run_cut_off_leaves_the_previous_file_and_its_partial_data() {
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("run.mcap");
    fs::write(&output, "the previous recording").unwrap();
    let mut out = OutputFile::create("--record", &output, true).unwrap();
    out.write_all(b"half of a new one").unwrap();
    drop(out);
    assert_eq!(
        fs::read_to_string(&output).unwrap(),
        "the previous recording"
    );
    let partial = partial_path(&output);
    assert_eq!(fs::read_to_string(&partial).unwrap(), "half of a new one");
    // The partial file may be the only copy of that run: not overwritten without --force.
    fs::remove_file(&output).unwrap();
    let e = plan(false, &dir.path().join("none"), &output).unwrap_err();
    assert!(matches!(e, FileError::PartialExists { .. }), "{e}");
    assert!(matches!(
        OutputFile::create("--record", &output, false),
        Err(FileError::PartialExists { .. })
    ));
    assert_eq!(fs::read_to_string(&partial).unwrap(), "half of a new one");
}

#[test]
fn a_commit_does_not_replace_a_file_that_appeared_meanwhile() {
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("out.json");
    let mut out = OutputFile::create("--out", &output, false).unwrap();
    out.write_all(b"mine").unwrap();
    fs::write(&output, "someone else's").unwrap();
    assert!(matches!(out.commit(), Err(FileError::Exists { .. })));
    assert_eq!(fs::read_to_string(&output).unwrap(), "someone else's");
    assert_eq!(
        fs::read_to_string(partial_path(&output)).unwrap(),
        "mine",
        "the data stays in the partial file"
    );
}

#[test]
fn a_discarded_output_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let output = dir.path().join("out.csv");
    OutputFile::create("--out", &output, false)
        .unwrap()
        .discard();
    assert!(!output.exists() && !partial_path(&output).exists());
}

#[test]
fn a_symlinked_output_replaces_its_target_not_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("target.csv");
    let link = dir.path().join("link.csv");
    fs::write(&target, "old").unwrap();
    std::os::unix::fs::symlink(&target, &link).unwrap();
    write_output("--out", &link, true, b"new").unwrap();
    assert!(
        fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert_eq!(fs::read_to_string(&target).unwrap(), "new");
}

#[test]
fn streams_are_written_in_place() {
    // /dev/null exists and is not a regular file: no refusal, no rename over it.
    let null = Path::new("/dev/null");
    FilePlan::new(false)
        .output("--poses", null)
        .check()
        .unwrap();
    write_output("--poses", null, false, b"discarded").unwrap();
    assert!(!partial_path(null).exists());
}

#[test]
fn an_output_in_a_missing_directory_or_on_a_directory_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no/such/dir/out.csv");
    let e = FilePlan::new(true)
        .output("--out", missing.as_path())
        .check()
        .unwrap_err();
    assert!(matches!(e, FileError::NoDirectory { .. }), "{e}");
    let e = FilePlan::new(true)
        .output("--out", dir.path())
        .check()
        .unwrap_err();
    assert!(matches!(e, FileError::IsDirectory { .. }), "{e}");
}

#[test]
fn an_output_directory_with_files_is_refused_without_force() {
    let dir = tempfile::tempdir().unwrap();
    FilePlan::new(false)
        .output_directory("--out", dir.path())
        .check()
        .unwrap();
    fs::write(dir.path().join("matrix.md"), "results").unwrap();
    let e = FilePlan::new(false)
        .output_directory("--out", dir.path())
        .check()
        .unwrap_err();
    assert!(matches!(e, FileError::Exists { .. }), "{e}");
    FilePlan::new(true)
        .output_directory("--out", dir.path())
        .check()
        .unwrap();
}

#[test]
fn inputs_must_be_regular_files_within_their_limit() {
    for device in ["/dev/zero", "/dev/urandom", "/dev/null"] {
        let e = open_input("--device", Path::new(device)).unwrap_err();
        assert!(matches!(e, FileError::NotRegular { .. }), "{device}: {e}");
        assert!(e.to_string().contains("character device"), "{e}");
    }
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(
        open_input("--frames", dir.path()),
        Err(FileError::IsDirectory { .. })
    ));
    // A FIFO is refused without being opened (which would wait for a writer).
    let fifo = dir.path().join("fifo");
    if std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        let e = read_input("--device", &fifo, 10).unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
    }
    let file = dir.path().join("device.json");
    fs::write(&file, vec![b' '; 1000]).unwrap();
    assert_eq!(read_input("--device", &file, 1000).unwrap().len(), 1000);
    let e = read_input("--device", &file, 999).unwrap_err();
    assert!(matches!(e, FileError::TooLarge { size: 1000, .. }), "{e}");
    let e = read_input("--device", &dir.path().join("absent"), 10).unwrap_err();
    assert!(matches!(e, FileError::Io { .. }) && !e.is_usage(), "{e}");
}
