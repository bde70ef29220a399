//! End-to-end tests of the `isph` binary under `mpirun` (one integration-test binary).
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BINARY: &str = env!("CARGO_BIN_EXE_isph");

fn case(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name)
}

/// Runs `isph args...` on `ranks` MPI ranks with a time limit (no test may hang).
fn isph(ranks: usize, args: &[&str]) -> Output {
    isph_with_env(ranks, args, &[])
}

/// `program` with the environment that lets mpirun run as root, oversubscribed.
fn mpi_command(program: &str) -> Command {
    let mut command = Command::new(program);
    command
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_rmaps_base_oversubscribe", "1");
    command
}

fn isph_with_env(ranks: usize, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = mpi_command("timeout");
    command
        .arg("300")
        .args([
            "mpirun",
            "--oversubscribe",
            "-n",
            &ranks.to_string(),
            BINARY,
        ])
        .args(args);
    for (key, value) in env {
        command.env(key, value);
    }
    let output = command.output().expect("cannot start mpirun");
    assert_ne!(output.status.code(), Some(124), "isph timed out: {args:?}");
    output
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn assert_success(output: &Output) {
    assert!(output.status.success(), "isph failed:\n{}", stderr(output));
}

/// One whole dataset of `particles.vtkhdf`, e.g. "PointData/id".
fn read_dataset<T: hdf5::H5Type>(dir: &Path, name: &str) -> Vec<T> {
    let file = hdf5::File::open(dir.join("particles.vtkhdf")).unwrap();
    file.dataset(&format!("VTKHDF/{name}"))
        .unwrap()
        .read_raw()
        .unwrap()
}

/// Last snapshot of a run: (ids, velocity rows, pressure), sorted by id.
fn last_snapshot(dir: &Path) -> (Vec<i64>, Vec<[f64; 3]>, Vec<f64>) {
    let counts: Vec<i64> = read_dataset(dir, "NumberOfPoints");
    let offsets: Vec<i64> = read_dataset(dir, "Steps/PointOffsets");
    let (start, n) = (
        *offsets.last().unwrap() as usize,
        *counts.last().unwrap() as usize,
    );
    let ids: Vec<i64> = read_dataset(dir, "PointData/id");
    let velocity: Vec<f64> = read_dataset(dir, "PointData/velocity");
    let pressure: Vec<f64> = read_dataset(dir, "PointData/pressure");
    let rows = (start..start + n)
        .map(|i| [velocity[3 * i], velocity[3 * i + 1], velocity[3 * i + 2]])
        .collect();
    (
        ids[start..start + n].to_vec(),
        rows,
        pressure[start..start + n].to_vec(),
    )
}

/// Columns of diagnostics.csv by name.
fn diagnostics(dir: &Path, column: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("diagnostics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let index = header
        .iter()
        .position(|h| *h == column)
        .unwrap_or_else(|| panic!("no column {column}"));
    lines
        .map(|line| line.split(',').nth(index).unwrap().parse().unwrap())
        .collect()
}

/// Largest absolute difference between two equally long sequences.
fn max_difference<'a>(
    a: impl IntoIterator<Item = &'a f64>,
    b: impl IntoIterator<Item = &'a f64>,
) -> f64 {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Largest absolute value.
fn max_magnitude<'a>(values: impl IntoIterator<Item = &'a f64>) -> f64 {
    values.into_iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Arguments running `case_file` into `dir` with `flags` and `--set` overrides.
fn case_args(case_file: &str, dir: &Path, flags: &[&str], overrides: &[&str]) -> Vec<String> {
    let mut args = vec![
        case(case_file).to_str().unwrap().to_string(),
        "-o".into(),
        dir.to_str().unwrap().into(),
    ];
    args.extend(flags.iter().map(|f| f.to_string()));
    for o in overrides {
        args.extend(["--set".to_string(), o.to_string()]);
    }
    args
}

/// Runs `isph` with `args` (from [`case_args`]) on `ranks` ranks.
fn isph_args(ranks: usize, args: &[String]) -> Output {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    isph(ranks, &args)
}

/// Runs `case_file` with `--set` overrides on `ranks` ranks into `dir`; panics on failure.
fn run_case(ranks: usize, case_file: &str, dir: &Path, overrides: &[&str]) {
    assert_success(&isph_args(
        ranks,
        &case_args(case_file, dir, &[], overrides),
    ));
}

/// The largest velocity and pressure differences between the last snapshots of two runs
/// of the same particles, relative to the first run's largest values.
fn relative_differences(dir: &Path, other_dir: &Path) -> (f64, f64) {
    let (ids, velocity, pressure) = last_snapshot(dir);
    let (other_ids, other_velocity, other_pressure) = last_snapshot(other_dir);
    assert_eq!(ids, other_ids);
    let dv = max_difference(velocity.iter().flatten(), other_velocity.iter().flatten())
        / max_magnitude(velocity.iter().flatten());
    let dp = max_difference(&pressure, &other_pressure) / max_magnitude(&pressure);
    (dv, dp)
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn check_prints_the_resolved_configuration() {
    let output = isph(
        1,
        &[case("lamb_oseen_dipole.toml").to_str().unwrap(), "--check"],
    );
    assert_success(&output);
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(text.contains("particles = 50273"), "{text}");
    assert!(
        text.contains("h = 0.211111") && text.contains("estimated dt"),
        "{text}"
    );
    let nr590 = isph(
        1,
        &[
            case("lamb_oseen_dipole.toml").to_str().unwrap(),
            "--check",
            "--set",
            "domain.rings=590",
        ],
    );
    assert!(String::from_utf8_lossy(&nr590.stdout).contains("particles = 1095444"));
}

#[test]
fn bad_input_is_one_line_error_on_every_rank_count() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_string()
    };
    let base = std::fs::read_to_string(case("lamb_oseen_dipole.toml")).unwrap();
    let malformed = write("malformed.toml", "name = \"x\"\nscheme = \n");
    let unknown = write("unknown.toml", &base.replace("rings = 126", "rimgs = 126"));
    let good = case("lamb_oseen_dipole.toml").to_str().unwrap().to_string();
    let blocker = write("not_a_dir", "a file where a directory should be");
    let unwritable = format!("{blocker}/out");
    let scenarios: Vec<(Vec<String>, &str)> = vec![
        (vec![malformed], "line 2"),
        (
            vec![unknown, "--set".into(), "time.end=0.1".into()],
            "rimgs",
        ),
        (
            vec![good.clone(), "--set".into(), "flow.reynolds=-100".into()],
            "flow.reynolds",
        ),
        (
            vec![good.clone(), "--set".into(), "sph.h_over_dx=0.8".into()],
            "sph.h_over_dx",
        ),
        (
            vec![
                good.clone(),
                "--set".into(),
                "solver.reuse_preconditioner_steps=0".into(),
            ],
            "solver.reuse_preconditioner_steps",
        ),
        (
            vec![
                good.clone(),
                "--set".into(),
                "solver.residual_norm=true".into(),
            ],
            "solver.residual_norm",
        ),
        (
            vec![dir.path().join("missing.toml").to_str().unwrap().into()],
            "cannot read case file",
        ),
        (
            vec![
                good.clone(),
                "--set".into(),
                "domain.rings=10".into(),
                "-o".into(),
                unwritable,
            ],
            "cannot create output directory",
        ),
    ];
    for ranks in [1, 2] {
        for (args, expected) in &scenarios {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let output = isph(ranks, &args);
            let text = stderr(&output);
            assert!(!output.status.success(), "{args:?} succeeded");
            assert!(!text.contains("panicked"), "{args:?} panicked:\n{text}");
            let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
            assert_eq!(errors.len(), 1, "{args:?} on {ranks} ranks:\n{text}");
            assert!(errors[0].contains(expected), "{args:?}: {}", errors[0]);
        }
    }
}

/// Runs the small dipole on `ranks` ranks into a fresh directory.
fn small_dipole(ranks: usize, dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        case("lamb_oseen_dipole.toml").to_str().unwrap().to_string(),
        "-o".into(),
        dir.to_str().unwrap().into(),
        "--set".into(),
        "domain.rings=32".into(),
        "--set".into(),
        "time.end=0.8".into(),
        "--set".into(),
        "output.interval=0.4".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    isph(ranks, &args)
}

/// Runs a case on 1, 2 and 3 ranks; returns the run directories and, for 2 and 3 ranks,
/// the largest velocity and pressure differences from the 1-rank run relative to its
/// largest values (particles matched by id).
fn compare_rank_counts(
    case_file: &str,
    overrides: &[&str],
) -> (Vec<tempfile::TempDir>, Vec<(f64, f64)>) {
    let dirs: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    for (k, dir) in dirs.iter().enumerate() {
        run_case(k + 1, case_file, dir.path(), overrides);
    }
    let (ids, reference, reference_p) = last_snapshot(dirs[0].path());
    let scale = max_magnitude(reference.iter().flatten());
    let p_scale = max_magnitude(&reference_p).max(f64::MIN_POSITIVE);
    let differences = dirs[1..]
        .iter()
        .map(|dir| {
            let (other_ids, velocity, pressure) = last_snapshot(dir.path());
            assert_eq!(ids, other_ids);
            let dv = max_difference(reference.iter().flatten(), velocity.iter().flatten());
            (
                dv / scale,
                max_difference(&reference_p, &pressure) / p_scale,
            )
        })
        .collect();
    (dirs, differences)
}

#[test]
fn dipole_gives_the_same_particles_on_one_two_and_three_ranks() {
    let overrides = ["domain.rings=32", "time.end=0.8", "output.interval=0.4"];
    let (dirs, differences) = compare_rank_counts("lamb_oseen_dipole.toml", &overrides);
    for (dv, dp) in differences {
        // CG to rtol 1e-13 with different block preconditioners and summation orders:
        // differences stay many orders of magnitude below the flow's scale.
        assert!(dv < 1e-8, "velocity differs by {dv:e} (relative)");
        assert!(dp < 1e-7, "pressure differs by {dp:e} (relative)");
    }
    let times = diagnostics(dirs[1].path(), "time");
    assert_eq!(*times.last().unwrap(), 0.8);
    assert_eq!(summary(dirs[1].path())["preconditioner"], "bjacobi+icc");
    assert_eq!(summary(dirs[0].path())["preconditioner"], "icc");
}

#[test]
fn dipole_centroid_descends_monotonically_after_the_first_time_unit() {
    let dir = tempfile::tempdir().unwrap();
    run_case(
        2,
        "lamb_oseen_dipole.toml",
        dir.path(),
        &["domain.rings=40", "time.end=4"],
    );
    let (time, y_v) = (
        diagnostics(dir.path(), "time"),
        diagnostics(dir.path(), "y_v"),
    );
    let after: Vec<f64> = time
        .iter()
        .zip(&y_v)
        .filter(|(t, _)| **t >= 1.0)
        .map(|(_, y)| *y)
        .collect();
    assert!(after.len() > 10);
    assert!(
        after.windows(2).all(|w| w[1] < w[0]),
        "y_v not decreasing: {after:?}"
    );
    assert!(*after.last().unwrap() < -0.3);
    let reasons = std::fs::read_to_string(dir.path().join("diagnostics.csv")).unwrap();
    assert!(reasons.lines().skip(2).all(|l| l.contains("CONVERGED")));
}

/// Relative error of vmax at t = 2 against the exact decay of an isolated Lamb-Oseen
/// vortex (R = 10, nr = 60, 2 ranks).
fn vortex_decay_error(scheme: &str, model: &str) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let (scheme, model) = (format!("scheme={scheme}"), format!("sph.viscosity={model}"));
    let overrides = [
        "domain.radius=10",
        "domain.rings=60",
        "time.end=2",
        &scheme,
        &model,
    ];
    run_case(2, "lamb_oseen_vortex.toml", dir.path(), &overrides);
    let vmax = *diagnostics(dir.path(), "vmax").last().unwrap();
    let exact = isph::init::lamb_oseen_exact_vmax(0.5, std::f64::consts::PI / 100.0, 2.0);
    (vmax - exact).abs() / exact
}

#[test]
fn lamb_oseen_vortex_decays_as_the_exact_solution_with_morris() {
    let error = vortex_decay_error("isph", "morris");
    // Measured 0.6%.
    assert!(
        error < 0.02,
        "ISPH Morris vmax off by {:.2}%",
        100.0 * error
    );
}

#[test]
fn petsc_options_from_the_command_line_and_environment_win() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(
        1,
        dir.path(),
        &["--set", "time.end=0.2", "--", "-pc_type", "jacobi"],
    ));
    assert_eq!(summary(dir.path())["preconditioner"], "jacobi");
    let env_dir = tempfile::tempdir().unwrap();
    let mut args = vec![case("lamb_oseen_dipole.toml").to_str().unwrap().to_string()];
    for extra in [
        "-o",
        env_dir.path().to_str().unwrap(),
        "--set",
        "domain.rings=20",
        "--set",
        "time.end=0.2",
    ] {
        args.push(extra.into());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = isph_with_env(1, &args, &[("PETSC_OPTIONS", "-pc_type none -ksp_monitor")]);
    assert_success(&output);
    assert_eq!(summary(env_dir.path())["preconditioner"], "none");
    assert!(String::from_utf8_lossy(&output.stdout).contains("KSP Residual norm"));
}

#[test]
fn the_residual_norm_reaches_petsc_and_every_solve_reports_its_true_residual() {
    for (extra, norm) in [
        (&[][..], "preconditioned"),
        (
            &["--set", "solver.residual_norm=unpreconditioned"][..],
            "unpreconditioned",
        ),
        (&["--", "-ksp_norm_type", "natural"][..], "natural"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        assert_success(&small_dipole(2, dir.path(), extra));
        let summary = summary(dir.path());
        assert_eq!(summary["residual_norm"], norm, "{extra:?}");
        let most = summary["max_true_residual"].as_f64().unwrap();
        let true_residuals = diagnostics(dir.path(), "true_residual");
        // The CSV keeps 7 digits.
        let csv_most = true_residuals[1..].iter().copied().fold(0.0, f64::max);
        assert!((csv_most - most).abs() <= 1e-6 * most, "{csv_most} {most}");
        // ‖b - A p‖ / ‖b‖ after each solve: near the 1e-13 tolerance, never zero.
        for (step, residual) in true_residuals.iter().enumerate().skip(1) {
            assert!(
                *residual > 0.0 && *residual < 1e-11,
                "{norm}: step {step}: {residual}"
            );
        }
    }
}

#[test]
fn a_petsc_option_nothing_reads_is_named_in_a_warning() {
    let never_used = |case_file: &str, options: &[&str]| {
        let dir = tempfile::tempdir().unwrap();
        let mut args = case_args(
            case_file,
            dir.path(),
            &[],
            &["domain.rings=20", "time.max_steps=1"],
        );
        args.push("--".into());
        args.extend(options.iter().map(|s| s.to_string()));
        let output = isph_args(2, &args);
        assert_success(&output);
        stderr(&output)
            .lines()
            .filter(|line| line.contains("was never used"))
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    // A misspelt option is named with its value; the ones PETSc reads are not, nor our
    // own BoomerAMG defaults, nor -options_left (read in PetscFinalize).
    let warnings = never_used(
        "lamb_oseen_dipole.toml",
        &[
            "-pc_typ",
            "jacobi",
            "-ksp_monitor",
            "-pc_type",
            "hypre",
            "-options_left",
            "no",
        ],
    );
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("-pc_typ jacobi"), "{warnings:?}");
    // WCSPH has no pressure solve, so no KSP option is read.
    let warnings = never_used("lamb_oseen_dipole_wcsph.toml", &["-ksp_monitor"]);
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("-ksp_monitor"), "{warnings:?}");
}

#[test]
fn petsc_icc_on_several_ranks_is_a_one_line_error_before_the_first_step() {
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(2, dir.path(), &["--", "-pc_type", "icc"]);
    assert!(!output.status.success());
    let text = stderr(&output);
    let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{text}");
    assert!(
        errors[0].contains("-pc_type icc has no parallel implementation"),
        "{text}"
    );
    assert!(!text.contains("step 1"), "{text}");
    // Naming PETSc's own solver package gets past that check, but not past the trial
    // set-up on a small matrix: still one line, before the first step, no MPI_Abort.
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(
        2,
        dir.path(),
        &[
            "--",
            "-pc_type",
            "icc",
            "-pc_factor_mat_solver_type",
            "petsc",
        ],
    );
    assert!(!output.status.success());
    let text = stderr(&output);
    let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{text}");
    assert!(errors[0].contains("small test matrix"), "{text}");
    assert!(
        !text.contains("step 1") && !text.contains("MPI_ABORT"),
        "{text}"
    );
    // On one rank it is PETSc's ICC.
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(
        1,
        dir.path(),
        &["--set", "time.max_steps=1", "--", "-pc_type", "icc"],
    ));
}

#[test]
fn cg_with_restricted_additive_schwarz_warns_that_it_is_not_symmetric() {
    let warning = "-pc_asm_type basic";
    for (asm_type, warns) in [("restrict", true), ("basic", false)] {
        let dir = tempfile::tempdir().unwrap();
        let output = small_dipole(
            2,
            dir.path(),
            &[
                "--set",
                "time.max_steps=1",
                "--",
                "-pc_type",
                "asm",
                "-pc_asm_type",
                asm_type,
                "-sub_pc_type",
                "icc",
            ],
        );
        assert_eq!(stderr(&output).contains(warning), warns, "{asm_type}");
        // The symmetric variant converges; the restricted one may not (on this lattice
        // CG stalls at its 10 000-iteration cap), which is why the warning is given.
        if !warns {
            assert_success(&output);
            assert_eq!(summary(dir.path())["preconditioner"], "asm+icc");
        }
    }
}

#[test]
fn a_failed_pressure_solve_stops_with_a_message_after_writing_the_state() {
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(2, dir.path(), &["--set", "solver.max_iterations=3"]);
    assert!(!output.status.success());
    let text = stderr(&output);
    let error = text
        .lines()
        .find(|l| l.starts_with("error:"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        error.contains("DIVERGED_ITS") && error.contains("step 1"),
        "{error}"
    );
    let summary = summary(dir.path());
    assert_eq!(summary["completed"], false);
    // The state at the start of the failed step is the initial snapshot: not repeated.
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(steps, vec![0.0]);
}

#[test]
fn a_solve_that_tests_no_tolerance_warns_and_a_non_finite_one_stops() {
    // An exact solve (Cholesky, no Krylov iterations): accepted, with its true residual.
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(
        1,
        dir.path(),
        &["--", "-ksp_type", "preonly", "-pc_type", "cholesky"],
    );
    assert_success(&output);
    assert!(
        stderr(&output).contains("without testing a tolerance (CONVERGED_ITS"),
        "{}",
        stderr(&output)
    );
    let true_residual = diagnostics(dir.path(), "true_residual");
    assert!(
        true_residual[1..].iter().all(|r| *r < 1e-12),
        "{true_residual:?}"
    );
    // A Richardson iteration scaled to overflow, with no norm to notice: CONVERGED_ITS
    // from PETSc, a non-finite pressure caught by its true residual.
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(
        2,
        dir.path(),
        &[
            "--",
            "-ksp_type",
            "richardson",
            "-ksp_richardson_scale",
            "1e300",
            "-ksp_norm_type",
            "none",
            "-ksp_max_it",
            "3",
        ],
    );
    assert!(!output.status.success());
    let text = stderr(&output);
    let error = text.lines().find(|l| l.starts_with("error:")).unwrap();
    assert!(error.contains("DIVERGED_NANORINF"), "{error}");
    assert_eq!(summary(dir.path())["completed"], false);
}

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
    let energy = diagnostics(dir.path(), "kinetic_energy");
    assert_eq!(energy.len(), 21);
    assert!(
        energy.iter().all(|e| *e <= energy[0] * (1.0 + 1e-4)),
        "{energy:?}"
    );
}

#[test]
fn runs_last_step_reaches_every_snapshot_time() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, dir.path(), &[]));
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(steps, vec![0.0, 0.4, 0.8]);
}

#[test]
fn still_fluid_stays_still_in_both_schemes() {
    for scheme in ["isph", "wcsph"] {
        let dir = tempfile::tempdir().unwrap();
        let scheme_key = format!("scheme={scheme}");
        run_case(
            2,
            "lamb_oseen_dipole.toml",
            dir.path(),
            &[
                &scheme_key,
                "flow.kind=still",
                "wcsph.sound_speed=2.0",
                "domain.rings=30",
                "time.end=1000",
                "time.max_steps=300",
            ],
        );
        let vmax = diagnostics(dir.path(), "vmax");
        assert_eq!(vmax.len(), 301);
        // Bound: no motion at all beyond round-off.
        assert!(
            vmax.iter().all(|v| *v < 1e-12),
            "{scheme}: max speed {:e}",
            vmax.iter().cloned().fold(0.0, f64::max)
        );
    }
}

#[test]
fn wcsph_lamb_oseen_vortex_decays_as_the_exact_solution() {
    for model in ["morris", "monaghan_cleary", "takeda"] {
        let error = vortex_decay_error("wcsph", model);
        // Measured: Morris 0.6%, Monaghan-Cleary 0.06%, Takeda 0.2%.
        assert!(
            error < 0.015,
            "WCSPH {model}: vmax off by {:.2}%",
            100.0 * error
        );
    }
}

#[test]
fn wcsph_dipole_agrees_on_one_two_three_ranks_and_only_dissipates() {
    let overrides = ["domain.rings=32", "time.end=1.0", "output.interval=0.5"];
    let (dirs, differences) = compare_rank_counts("lamb_oseen_dipole_wcsph.toml", &overrides);
    for (dv, dp) in differences {
        // Explicit scheme: only the order of floating-point sums differs between rank
        // counts (ghosts come after owned particles); over ~130 steps that stays near 1e-13.
        assert!(
            dv < 1e-10 && dp < 1e-10,
            "relative differences {dv:e} (velocity), {dp:e} (pressure)"
        );
    }
    let energy = diagnostics(dirs[1].path(), "kinetic_energy");
    // Viscous flow only dissipates; WCSPH may trade a little with compression: bound 1e-4.
    assert!(
        energy.iter().all(|e| *e <= energy[0] * (1.0 + 1e-4)),
        "kinetic energy grew: {energy:?}"
    );
    assert!(*energy.last().unwrap() < energy[0]);
    assert_eq!(summary(dirs[1].path())["scheme"], "wcsph");
}

#[test]
fn wcsph_refuses_a_sound_speed_with_mach_above_0_3() {
    let dir = tempfile::tempdir().unwrap();
    let output = isph(
        1,
        &[
            case("lamb_oseen_dipole_wcsph.toml").to_str().unwrap(),
            "-o",
            dir.path().to_str().unwrap(),
            "--set",
            "domain.rings=20",
            "--set",
            "wcsph.sound_speed=1.0",
        ],
    );
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("wcsph.sound_speed"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn boomeramg_with_the_null_space_is_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(
        1,
        dir.path(),
        &[
            "--set",
            "solver.pc=hypre",
            "--set",
            "solver.pressure_reference=nullspace",
            "--set",
            "time.max_steps=1",
        ],
    );
    // Whether this first step converges or not, the user was told beforehand.
    let text = stderr(&output);
    assert!(
        text.contains("BoomerAMG with solver.pressure_reference = \"nullspace\""),
        "{text}"
    );
}

#[test]
fn a_reused_preconditioner_gives_the_same_flow_with_fewer_set_ups() {
    // hypre BoomerAMG rebuilt every step, and reused over up to 4 steps (lists with a
    // skin keep the rows of the particles meanwhile); warm start in both. One snapshot
    // interval, since every snapshot ends the lists' life.
    let common = [
        "--set",
        "solver.pc=hypre",
        "--set",
        "solver.initial_guess=previous",
        "--set",
        "time.end=2.4",
        "--set",
        "output.interval=2.4",
    ];
    let fresh = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, fresh.path(), &common));
    let reused = tempfile::tempdir().unwrap();
    let mut args = common.to_vec();
    args.extend(["--set", "solver.reuse_preconditioner_steps=4"]);
    assert_success(&small_dipole(2, reused.path(), &args));

    let (steps, fresh_setups) = (
        summary(fresh.path())["steps"].as_u64().unwrap(),
        summary(fresh.path())["preconditioner_setups"]
            .as_u64()
            .unwrap(),
    );
    assert_eq!(fresh_setups, steps);
    let reused_summary = summary(reused.path());
    assert_eq!(reused_summary["steps"].as_u64().unwrap(), steps);
    let setups = reused_summary["preconditioner_setups"].as_u64().unwrap();
    let builds = reused_summary["neighbor_list_builds"].as_u64().unwrap();
    // This run's steps are CFL-limited, so particles move up to the skin's bound: the
    // lists (and the preconditioner with them) still last their 4 steps.
    assert_eq!(
        builds,
        steps.div_ceil(4),
        "{builds} list builds in {steps} steps"
    );
    assert_eq!(setups, builds, "{setups} set-ups in {steps} steps");
    // Set-up seconds are zero exactly on the steps that reused the preconditioner.
    let setup_seconds = diagnostics(reused.path(), "setup_seconds");
    let zero_setups = setup_seconds[1..].iter().filter(|&&s| s == 0.0).count() as u64;
    assert_eq!(zero_setups, steps - setups);
    // Both runs solve every step to rtol 1e-13: the flows agree far below their scale.
    let (dv, dp) = relative_differences(fresh.path(), reused.path());
    assert!(dv < 1e-8, "velocity differs by {dv:e} (relative)");
    assert!(dp < 1e-7, "pressure differs by {dp:e} (relative)");
}

#[test]
fn the_null_space_gives_the_pinned_pressure_field() {
    let pinned = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, pinned.path(), &[]));
    let free = tempfile::tempdir().unwrap();
    let args = ["--set", "solver.pressure_reference=nullspace"];
    assert_success(&small_dipole(2, free.path(), &args));
    let (_, _, pressure) = last_snapshot(pinned.path());
    let (_, _, other_pressure) = last_snapshot(free.path());
    assert_eq!(pressure[0], 0.0, "p = 0 at the centre particle (id 0)");
    assert!(other_pressure[0].abs() < 1e-9 * max_magnitude(&pressure));
    let (dv, dp) = relative_differences(pinned.path(), free.path());
    assert!(dv < 1e-8, "velocity differs by {dv:e} (relative)");
    assert!(dp < 1e-7, "pressure differs by {dp:e} (relative)");
}

#[test]
fn the_symmetric_operator_gives_the_flow_and_iterations_of_petsc_aij() {
    // Three ranks: rows coupled to both other ranks' columns go through the ghost scatter.
    let runs: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    for (dir, operator) in runs.iter().zip(["symmetric", "aij"]) {
        let set = format!("solver.operator={operator}");
        assert_success(&small_dipole(3, dir.path(), &["--set", &set]));
        assert_eq!(summary(dir.path())["krylov_operator"], operator);
    }
    let (dv, dp) = relative_differences(runs[0].path(), runs[1].path());
    // The same A, summed in another order: differences at the solver tolerance's level.
    assert!(dv < 1e-10, "velocity differs by {dv:e} (relative)");
    assert!(dp < 1e-9, "pressure differs by {dp:e} (relative)");
    let symmetric = diagnostics(runs[0].path(), "ksp_iterations");
    let aij = diagnostics(runs[1].path(), "ksp_iterations");
    assert_eq!(symmetric.len(), aij.len());
    for (step, (s, a)) in symmetric.iter().zip(&aij).enumerate() {
        assert!(
            (s - a).abs() <= 1.0,
            "step {step}: {s} against {a} iterations"
        );
    }
}

#[test]
fn a_preconditioner_from_the_near_pairs_changes_iterations_not_the_flow() {
    // ICC (block Jacobi on 2 ranks) built from the pairs within 2h only, with CG on the
    // whole A through the shell or through PETSc's AIJ (then two AIJ matrices).
    let runs: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    let settings: [&[&str]; 3] = [
        &[],
        &["--set", "solver.preconditioner_support=2"],
        &[
            "--set",
            "solver.preconditioner_support=2",
            "--set",
            "solver.operator=aij",
        ],
    ];
    for (dir, extra) in runs.iter().zip(settings) {
        assert_success(&small_dipole(2, dir.path(), extra));
    }
    let whole = summary(runs[0].path());
    assert_eq!(whole["preconditioner_support"], 3.0);
    assert_eq!(
        whole["preconditioner_matrix_nonzeros"],
        whole["pressure_matrix_nonzeros"]
    );
    let full_iterations = diagnostics(runs[0].path(), "ksp_iterations");
    for near in &runs[1..] {
        let near_summary = summary(near.path());
        assert_eq!(near_summary["preconditioner_support"], 2.0);
        let (kept, all) = (
            near_summary["preconditioner_matrix_nonzeros"]
                .as_f64()
                .unwrap(),
            near_summary["pressure_matrix_nonzeros"].as_f64().unwrap(),
        );
        assert!(kept > 0.3 * all && kept < 0.6 * all, "{kept} of {all}");
        let (dv, dp) = relative_differences(runs[0].path(), near.path());
        assert!(dv < 1e-10, "velocity differs by {dv:e} (relative)");
        assert!(dp < 1e-9, "pressure differs by {dp:e} (relative)");
        let iterations = diagnostics(near.path(), "ksp_iterations");
        let (sum_near, sum_full) = (
            iterations.iter().sum::<f64>(),
            full_iterations.iter().sum::<f64>(),
        );
        assert!(
            sum_near > sum_full,
            "a sparser ICC factor takes more iterations: {sum_near} against {sum_full}"
        );
    }
}

/// Runs `case_file` (at `rings`) to t = 2 `half` in one go, and to t = `half` and then
/// `--resume`d to 2 `half` after a simulated kill (a diagnostics line beyond the
/// snapshot, a later snapshot cut short), both with the `extra` overrides; returns the
/// relative velocity and pressure differences of the final states.
fn whole_and_resumed_runs(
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
    {
        let file = hdf5::File::open_rw(part.path().join("particles.vtkhdf")).unwrap();
        let points = file.dataset("VTKHDF/Points").unwrap();
        let rows = points.shape()[0];
        points.resize([rows + 100, 3]).unwrap();
    }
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
        "solver.pc=hypre",
        "solver.initial_guess=previous",
        "solver.reuse_preconditioner_steps=3",
        "solver.preconditioner_support=2.5",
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
    let overrides = ["domain.rings=48", "time.end=6"];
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
