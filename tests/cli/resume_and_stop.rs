//! Resuming runs, stopping on SIGUSR1, resuming after a blow-up, resume errors and
//! the refusal to overwrite an earlier run.
use crate::common::*;
use std::process::Command;

#[test]
fn a_blown_up_run_keeps_its_last_finite_snapshot_and_resumes_from_it() {
    // Re = 0.001 (ν ≈ 3100) with a fixed Δt 1400 times its viscous limit: the first step
    // turns the dipole's energy of 2.1 into ~4.5e4.
    let dir = tempfile::tempdir().unwrap();
    let common = [
        "--set",
        "domain.rings=20",
        "--set",
        "flow.reynolds=1e-3",
        "--set",
        "output.interval=0.5",
    ];
    let args = |extra: &[&str]| -> Vec<String> {
        let mut args = vec![
            case("lamb_oseen_dipole_wcsph.toml")
                .to_str()
                .unwrap()
                .to_string(),
            "-o".into(),
            dir.path().to_str().unwrap().into(),
        ];
        args.extend(common.iter().chain(extra).map(|s| s.to_string()));
        args
    };
    let output = isph_args(2, &args(&["--set", "time.dt=0.1", "--set", "time.end=1"]));
    assert!(!output.status.success());
    let text = stderr(&output);
    assert!(
        text.contains("time.dt = 1.000e-1 is 1420.8") && text.contains("viscous limit"),
        "{text}"
    );
    let error = text.lines().find(|l| l.starts_with("error:")).unwrap();
    assert!(
        error.contains("blew up at step 1") && error.contains("blowup.vtkhdf"),
        "{error}"
    );
    let blown: Vec<f64> = {
        let file = hdf5::File::open(dir.path().join("blowup.vtkhdf")).unwrap();
        let values = file.dataset("VTKHDF/Steps/Values").unwrap();
        values.read_raw().unwrap()
    };
    assert_eq!(blown, vec![0.1]);
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(
        steps,
        vec![0.0],
        "particles.vtkhdf ends with the last finite state"
    );
    assert_eq!(
        file_series(dir.path()),
        series_of(&steps),
        "so does the file series"
    );
    assert_eq!(summary(dir.path())["completed"], false);
    // Resumed from t = 0 with a stable Δt (limit h²/(8ν) ≈ 7e-5), the run goes on.
    let resumed = args(&[
        "--set",
        "time.dt=5e-5",
        "--set",
        "time.end=1e-3",
        "--resume",
    ]);
    assert_success(&isph_args(2, &resumed));
    assert_eq!(summary(dir.path())["completed"], true);
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(steps.len(), 2);
    assert_eq!(file_series(dir.path()), series_of(&steps));
    let energy = diagnostics(dir.path(), "kinetic_energy");
    assert_eq!(energy.len(), 21);
    assert!(
        energy.iter().all(|e| *e <= energy[0] * (1.0 + 1e-4)),
        "{energy:?}"
    );
}

/// Runs `case_file` (at `rings`) to t = 2 `half` in one go, and to t = `half` and then
/// `--resume`d to 2 `half` after a simulated kill (a diagnostics line beyond the
/// snapshot, a later snapshot cut short), both with the `extra` overrides; returns the
/// relative velocity and pressure differences of the final states.
pub(crate) fn whole_and_resumed_runs(
    case_file: &str,
    ranks: usize,
    rings: usize,
    half: f64,
    extra: &[&str],
) -> (f64, f64) {
    let (whole, part) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (rings, interval) = (
        format!("domain.rings={rings}"),
        format!("output.interval={half}"),
    );
    let (end, half_end) = (
        format!("time.end={}", 2.0 * half),
        format!("time.end={half}"),
    );
    let base = [&[rings.as_str(), interval.as_str()][..], extra].concat();
    run_case(
        ranks,
        case_file,
        whole.path(),
        &[&base[..], &[end.as_str()]].concat(),
    );
    run_case(
        ranks,
        case_file,
        part.path(),
        &[&base[..], &[half_end.as_str()]].concat(),
    );
    // The kill: one more step logged, and half a snapshot's rows appended.
    let csv = part.path().join("diagnostics.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let last = text.lines().last().unwrap().to_string();
    let fields: Vec<&str> = last.split(',').collect();
    let step: usize = fields[0].parse().unwrap();
    let time: f64 = fields[1].parse().unwrap();
    let extra = format!("{},{},{}\n", step + 1, time + 0.1, fields[2..].join(","));
    std::fs::write(&csv, text + &extra).unwrap();
    // A kill inside the next snapshot's write leaves its temporary file (or, after its
    // rename, the file itself) and a temporary index.
    let snapshots = part.path().join("particles");
    std::fs::copy(
        snapshots.join("000001.vtkhdf"),
        snapshots.join("000002.vtkhdf"),
    )
    .unwrap();
    std::fs::write(snapshots.join("000003.vtkhdf.tmp"), b"torn").unwrap();
    std::fs::write(part.path().join("particles.vtkhdf.tmp"), b"torn").unwrap();
    let overrides = [&base[..], &[end.as_str()]].concat();
    let output = isph_args(
        ranks,
        &case_args(case_file, part.path(), &["--resume"], &overrides),
    );
    assert_success(&output);
    assert!(stderr(&output).contains(&format!("resuming at t = {half}")));
    // One line per step, no step twice; three snapshots (t = 0, 0.4, 0.8), none torn.
    let (steps, resumed_steps) = (
        diagnostics(whole.path(), "step"),
        diagnostics(part.path(), "step"),
    );
    assert_eq!(steps, resumed_steps);
    let times: Vec<f64> = read_dataset(part.path(), "Steps/Values");
    assert_eq!(times, vec![0.0, half, 2.0 * half]);
    let counts: Vec<i64> = read_dataset(part.path(), "NumberOfPoints");
    let points: Vec<f64> = read_dataset(part.path(), "Points");
    assert_eq!(points.len() as i64, 3 * counts.iter().sum::<i64>());
    let summary = summary(part.path());
    assert_eq!(summary["resumed_from_time"], half);
    assert!(
        summary["run_wall_seconds"].as_f64().unwrap() > summary["wall_seconds"].as_f64().unwrap()
    );

    let (ids, velocity, pressure) = last_snapshot(whole.path());
    let (resumed_ids, resumed_velocity, resumed_pressure) = last_snapshot(part.path());
    assert_eq!(ids, resumed_ids);
    let dv = max_difference(velocity.iter().flatten(), resumed_velocity.iter().flatten())
        / max_magnitude(velocity.iter().flatten());
    let dp = max_difference(&pressure, &resumed_pressure) / max_magnitude(&pressure);
    eprintln!(
        "{case_file} on {ranks} rank(s), {} steps: dv {dv:e}, dp {dp:e}",
        steps.len() - 1
    );
    (dv, dp)
}

#[test]
fn a_resumed_run_continues_as_if_never_stopped() {
    // One rank, ISPH: the same operations in the same order, so the same bits.
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 1, 48, 1.0, &[]);
    assert!(dv == 0.0 && dp == 0.0, "ISPH, 1 rank: {dv:e}, {dp:e}");
    // Also with a skin and a reused preconditioner (the nr = 590 case's solver): every
    // snapshot ends the lists' life, so both runs rebuild on the same steps.
    // Reuse 3: the snapshot at t = 1 falls inside a reuse period (with 4 it ends one,
    // and the test would pass without the rebuild).
    let reuse = [
        "isph.pressure_solver.pc=hypre",
        "isph.pressure_solver.initial_guess=previous",
        "isph.pressure_solver.reuse_preconditioner_steps=3",
        "isph.pressure_solver.preconditioner_support=2.5",
    ];
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 1, 48, 1.0, &reuse);
    assert!(
        dv == 0.0 && dp == 0.0,
        "ISPH with reuse, 1 rank: {dv:e}, {dp:e}"
    );
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole_wcsph.toml", 1, 32, 0.4, &[]);
    assert!(dv == 0.0 && dp == 0.0, "WCSPH, 1 rank: {dv:e}, {dp:e}");
    // Two ranks: the resumed run partitions afresh, so its block-Jacobi blocks differ:
    // agreement to the solver's tolerance, as between rank counts.
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 2, 48, 1.0, &[]);
    assert!(dv < 1e-8 && dp < 1e-7, "ISPH, 2 ranks: {dv:e}, {dp:e}");
    // WCSPH keeps its last Δt and rates: only the order of sums may differ.
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole_wcsph.toml", 2, 32, 0.4, &[]);
    assert!(dv < 1e-10 && dp < 1e-10, "WCSPH, 2 ranks: {dv:e}, {dp:e}");
}

#[test]
fn sigusr1_stops_after_a_snapshot_that_resume_continues_from() {
    let (whole, part) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // The vorticity every 0.3 (about every other step): the stop measures it too.
    let overrides = [
        "domain.rings=48",
        "time.end=6",
        "output.vorticity_interval=0.3",
    ];
    run_case(1, "lamb_oseen_dipole.toml", whole.path(), &overrides);
    // Signal mpirun itself (it forwards SIGUSR1 to the ranks) once a few steps are done.
    let args = case_args("lamb_oseen_dipole.toml", part.path(), &[], &overrides);
    let mut child = mpi_command("mpirun")
        .args(["--oversubscribe", "-n", "1", BINARY])
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("cannot start mpirun");
    let csv = part.path().join("diagnostics.csv");
    let started = std::time::Instant::now();
    let timed_out = || started.elapsed().as_secs() > 300;
    let lines = || std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
    while lines() < 4 && !timed_out() {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(lines() >= 4, "no steps logged");
    let signalled = Command::new("kill")
        .args(["-USR1", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(signalled.success());
    // No test may hang: give up (and kill mpirun) if the stop does not come.
    while child.try_wait().unwrap().is_none() {
        if timed_out() {
            child.kill().unwrap();
            panic!("isph did not stop after SIGUSR1");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let output = child.wait_with_output().unwrap();
    assert_success(&output);
    assert!(
        stderr(&output).contains("stopped on request"),
        "{}",
        stderr(&output)
    );
    let stopped = summary(part.path());
    assert_eq!(stopped["completed"], false);
    assert_eq!(stopped["stopped_on_request"], true);
    // The last line of diagnostics.csv is the state of the last snapshot, before t = 6.
    let times: Vec<f64> = read_dataset(part.path(), "Steps/Values");
    let stop_time = *diagnostics(part.path(), "time").last().unwrap();
    assert_eq!(*times.last().unwrap(), stop_time);
    assert!(stop_time < 6.0, "the run ended before the signal came");
    let stop_centroid = *diagnostics(part.path(), "y_c").last().unwrap();
    assert!(
        !stop_centroid.is_nan(),
        "the stop's vorticity is not measured"
    );

    let resumed = isph_args(
        1,
        &case_args(
            "lamb_oseen_dipole.toml",
            part.path(),
            &["--resume"],
            &overrides,
        ),
    );
    assert_success(&resumed);
    assert_eq!(summary(part.path())["completed"], true);
    assert_eq!(
        diagnostics(whole.path(), "step"),
        diagnostics(part.path(), "step")
    );
    // One rank: the same operations in the same order, so the same bits.
    assert_eq!(last_snapshot(whole.path()), last_snapshot(part.path()));
    // The same vorticity wherever the whole run measured it (the stopped one also at the
    // stop), and the same energy budget over the run.
    let (y_whole, y_part) = (
        diagnostics(whole.path(), "y_c"),
        diagnostics(part.path(), "y_c"),
    );
    assert!(y_whole.iter().any(|y| y.is_nan()), "measured every step");
    for (k, (a, b)) in y_whole.iter().zip(&y_part).enumerate() {
        assert!(a.is_nan() || a == b, "step {k}: y_c {a} against {b}");
    }
    let viscous_loss = |dir: &std::path::Path| {
        let (time, rate) = (
            diagnostics(dir, "time"),
            diagnostics(dir, "viscous_dissipation"),
        );
        let (mut total, mut since) = (0.0, time[0]);
        for (t, r) in time.iter().zip(&rate).skip(1) {
            if !r.is_nan() {
                total += r * (t - since);
                since = *t;
            }
        }
        total
    };
    let (a, b) = (viscous_loss(whole.path()), viscous_loss(part.path()));
    assert!((a - b).abs() <= 0.02 * a, "2ν∫Z dt {a} against {b}");
}

#[test]
fn resume_without_an_earlier_run_is_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let resume = |overrides: &[&str]| {
        let args = case_args(
            "lamb_oseen_dipole.toml",
            dir.path(),
            &["--resume"],
            overrides,
        );
        isph_args(2, &args)
    };
    let output = resume(&[]);
    assert!(!output.status.success());
    let message = stderr(&output);
    assert_eq!(message.matches("error:").count(), 1, "{message}");
    assert!(
        message.contains("cannot resume") && message.contains("does not exist"),
        "{message}"
    );
    // A run resumed with other physics is refused, naming the keys.
    run_case(
        2,
        "lamb_oseen_dipole.toml",
        dir.path(),
        &["domain.rings=20", "time.end=0.2"],
    );
    let output = resume(&["domain.rings=20", "sph.viscosity=takeda"]);
    assert!(!output.status.success());
    let message = stderr(&output);
    assert_eq!(message.matches("error:").count(), 1, "{message}");
    assert!(message.contains("sph.viscosity"), "{message}");
}

#[test]
fn a_new_run_does_not_replace_one_in_its_directory_without_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let run = |flags: &[&str]| {
        let args = case_args(
            "lamb_oseen_dipole.toml",
            dir.path(),
            flags,
            &["domain.rings=20", "time.end=0.2", "output.interval=0.1"],
        );
        isph_args(2, &args)
    };
    assert_success(&run(&[]));
    let before = std::fs::read(dir.path().join("diagnostics.csv")).unwrap();
    let output = run(&[]);
    assert!(!output.status.success());
    let message = stderr(&output);
    assert_eq!(message.matches("error:").count(), 1, "{message}");
    assert!(
        message.contains("already holds a run")
            && message.contains("particles.vtkhdf, diagnostics.csv")
            && message.contains("--overwrite"),
        "{message}"
    );
    assert_eq!(
        std::fs::read(dir.path().join("diagnostics.csv")).unwrap(),
        before,
        "the refused run left the old one as it was"
    );
    assert_success(&run(&["--overwrite"]));
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(steps.len(), 3, "{steps:?}");
    assert!((steps[2] - 0.2).abs() < 1e-12, "{steps:?}");
    // --overwrite and --resume contradict each other.
    assert!(!run(&["--overwrite", "--resume"]).status.success());
}
