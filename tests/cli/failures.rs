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
fn a_full_disk_on_the_writing_rank_is_a_one_line_error_on_every_rank() {
    // Rank 0 (the writer) alone gets a 4 MB file-size limit, with SIGXFSZ ignored so that
    // the write fails with EFBIG instead of killing it: the first snapshots fit, a later
    // one does not. Every rank ends with the error, none hangs or crashes.
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let args = [
        case("lamb_oseen_dipole.toml").to_str().unwrap().to_string(),
        "-o".into(),
        run_dir.to_str().unwrap().into(),
        "--set".into(),
        "domain.rings=32".into(),
        "--set".into(),
        "time.end=1".into(),
        "--set".into(),
        "output.interval=0.1".into(),
    ];
    let limited = format!(
        "trap '' XFSZ; ulimit -f 8000; exec {BINARY} {}",
        args.join(" ")
    );
    let started = Instant::now();
    let output = mpi_command("timeout")
        .args([
            "300",
            "mpirun",
            "--oversubscribe",
            "-n",
            "1",
            "sh",
            "-c",
            &limited,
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
    assert!(errors[0].contains("File too large"), "{}", errors[0]);
}
