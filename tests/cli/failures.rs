//! One rank failing ends every rank promptly, with a non-zero exit and a message that
//! names the rank and the cause (faults from the test hook `ISPH_TEST_FAULT`, see
//! `src/fault.rs`); a full disk on the writing rank is a one-line error.
use crate::common::*;
use std::time::{Duration, Instant};

/// How long the other ranks may take to end once one has failed (the run itself, to the
/// fault at step 5 of nr = 48, takes a few seconds).
const PROMPT: Duration = Duration::from_secs(60);

fn run_with_fault(fault: &str) -> (std::process::Output, Duration) {
    let dir = tempfile::tempdir().unwrap();
    let case_file = case("lamb_oseen_dipole.toml");
    let output_dir = dir.path().join("run");
    let started = Instant::now();
    let output = isph_with_env(
        3,
        &[
            case_file.to_str().unwrap(),
            "-o",
            output_dir.to_str().unwrap(),
            "--set",
            "domain.rings=48",
        ],
        &[("ISPH_TEST_FAULT", fault)],
    );
    (output, started.elapsed())
}

#[test]
fn a_panic_on_one_rank_ends_every_rank() {
    // Unwinding would reach MPI_Finalize while the other ranks wait in a collective: the
    // job hung until killed. The panic hook aborts them all.
    let (output, elapsed) = run_with_fault("panic:1:5");
    let text = stderr(&output);
    eprintln!(
        "panic on rank 1: exit {:?} after {elapsed:?}",
        output.status.code()
    );
    assert!(!output.status.success());
    assert!(elapsed < PROMPT, "took {elapsed:?}");
    assert!(text.contains("rank 1 panicked"), "{text}");
    assert!(text.contains("panics after step 5"), "{text}");
}

#[test]
fn a_rank_killed_by_a_signal_ends_every_rank() {
    let (output, elapsed) = run_with_fault("kill:2:5");
    let text = stderr(&output);
    eprintln!(
        "SIGKILL on rank 2: exit {:?} after {elapsed:?}",
        output.status.code()
    );
    assert!(!output.status.success());
    assert!(elapsed < PROMPT, "took {elapsed:?}");
    assert!(
        text.contains("rank 2") && text.contains("signal 9"),
        "{text}"
    );
}

#[test]
fn a_full_disk_on_the_writing_rank_is_a_one_line_error_that_keeps_the_earlier_snapshots() {
    // After step 3, rank 0 (the writer) may write files of at most 64 KiB (the hook
    // lowers its file-size limit; SIGXFSZ is ignored, so the write fails with EFBIG as
    // on a full disk) while rank 1 computes: the snapshot of t = 0.5 cannot be written.
    // Every rank ends with one error line, none hangs or crashes; the snapshots of t = 0
    // and 0.25 stay readable, and once the space is back the run resumes to its end.
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let args = case_args(
        "lamb_oseen_dipole.toml",
        &run_dir,
        &[],
        &["domain.rings=32", "time.end=1", "output.interval=0.25"],
    );
    let writer = format!("trap '' XFSZ; exec {BINARY} {}", args.join(" "));
    let started = Instant::now();
    let output = mpi_command("timeout")
        .env("ISPH_TEST_FAULT", "disk-full:0:3")
        .args([
            "300",
            "mpirun",
            "--oversubscribe",
            "-n",
            "1",
            "sh",
            "-c",
            &writer,
            ":",
            "-n",
            "1",
            BINARY,
        ])
        .args(&args)
        .output()
        .unwrap();
    let elapsed = started.elapsed();
    let text = stderr(&output);
    eprintln!(
        "full disk: exit {:?} after {elapsed:?}",
        output.status.code()
    );
    assert_eq!(output.status.code(), Some(1), "{text}");
    assert!(elapsed < PROMPT);
    let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{text}");
    assert!(
        errors[0].contains("000002.vtkhdf") && errors[0].contains("File too large"),
        "{}",
        errors[0]
    );
    let times: Vec<f64> = read_dataset(&run_dir, "Steps/Values");
    assert_eq!(times, [0.0, 0.25]);
    let ids: Vec<i64> = read_dataset(&run_dir, "PointData/id");
    assert_eq!(ids.len(), 2 * 3319);
    assert_eq!(snapshots_listed(&[&run_dir]), [2]);
    let resumed: Vec<&str> = args
        .iter()
        .map(String::as_str)
        .chain(["--resume"])
        .collect();
    assert_success(&isph(2, &resumed));
    let times: Vec<f64> = read_dataset(&run_dir, "Steps/Values");
    assert_eq!(times, [0.0, 0.25, 0.5, 0.75, 1.0]);
}
