//! The pressure solve: PETSc options, residual norms, preconditioners and their
//! warnings and refusals, failed or untested solves, every preconditioner with either
//! pressure reference, preconditioner reuse, the null space, the symmetric operator and
//! the near-pair preconditioner.
use crate::common::*;
use std::path::Path;

#[test]
fn petsc_options_from_the_command_line_and_environment_win() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(
        1,
        dir.path(),
        &["--set", "time.end=0.2", "--", "-pressure_pc_type", "jacobi"],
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
    let output = isph_with_env(
        1,
        &args,
        &[("PETSC_OPTIONS", "-pressure_pc_type none -ksp_monitor")],
    );
    assert_success(&output);
    assert_eq!(summary(env_dir.path())["preconditioner"], "none");
    assert!(String::from_utf8_lossy(&output.stdout).contains("KSP Residual norm"));
}

#[test]
fn the_residual_norm_reaches_petsc_and_every_solve_reports_its_true_residual() {
    for (extra, norm) in [
        (&[][..], "preconditioned"),
        (
            &[
                "--set",
                "isph.pressure_solver.residual_norm=unpreconditioned",
            ][..],
            "unpreconditioned",
        ),
        (&["--", "-pressure_ksp_norm_type", "natural"][..], "natural"),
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
            "-pressure_pc_typ",
            "jacobi",
            "-pressure_ksp_monitor",
            "-pressure_pc_type",
            "hypre",
            "-options_left",
            "no",
        ],
    );
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains("-pressure_pc_typ jacobi"),
        "{warnings:?}"
    );
    // WCSPH has no pressure solve, so no KSP option is read.
    for option in ["-pressure_ksp_monitor", "-ksp_monitor"] {
        let warnings = never_used("lamb_oseen_dipole_wcsph.toml", &[option]);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(
            warnings[0].contains(&format!("{option} was never used")),
            "{warnings:?}"
        );
    }
}

#[test]
fn petsc_icc_on_several_ranks_is_a_one_line_error_before_the_first_step() {
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(2, dir.path(), &["--", "-pressure_pc_type", "icc"]);
    assert!(!output.status.success());
    let text = stderr(&output);
    let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{text}");
    assert!(
        errors[0].contains("-pressure_pc_type icc has no parallel implementation"),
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
            "-pressure_pc_type",
            "icc",
            "-pressure_pc_factor_mat_solver_type",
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
        &[
            "--set",
            "time.max_steps=1",
            "--",
            "-pressure_pc_type",
            "icc",
        ],
    ));
}

#[test]
fn cg_with_restricted_additive_schwarz_warns_that_it_is_not_symmetric() {
    let warning = "-pressure_pc_asm_type basic";
    for (asm_type, warns) in [("restrict", true), ("basic", false)] {
        let dir = tempfile::tempdir().unwrap();
        let output = small_dipole(
            2,
            dir.path(),
            &[
                "--set",
                "time.max_steps=1",
                "--",
                "-pressure_pc_type",
                "asm",
                "-pressure_pc_asm_type",
                asm_type,
                "-pressure_sub_pc_type",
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
    let output = small_dipole(
        2,
        dir.path(),
        &["--set", "isph.pressure_solver.max_iterations=3"],
    );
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
        &[
            "--",
            "-pressure_ksp_type",
            "preonly",
            "-pressure_pc_type",
            "cholesky",
        ],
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
            "-pressure_ksp_type",
            "richardson",
            "-pressure_ksp_richardson_scale",
            "1e300",
            "-pressure_ksp_norm_type",
            "none",
            "-pressure_ksp_max_it",
            "3",
        ],
    );
    assert!(!output.status.success());
    let text = stderr(&output);
    let error = text.lines().find(|l| l.starts_with("error:")).unwrap();
    assert!(error.contains("DIVERGED_NANORINF"), "{error}");
    assert_eq!(summary(dir.path())["completed"], false);
}

/// The pressure solve's converged reason of each step after the first row (step 0, which
/// has none), from diagnostics.csv.
fn solve_reasons(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("diagnostics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let index = header.iter().position(|h| *h == "ksp_reason").unwrap();
    lines
        .skip(1)
        .map(|line| line.split(',').nth(index).unwrap().to_string())
        .collect()
}

/// Asserts that the run in `dir` took `steps` steps, each solve converged to its rtol.
fn assert_every_solve_converged(dir: &Path, steps: u64, what: &str) {
    let summary = summary(dir);
    assert_eq!(summary["completed"], true, "{what}");
    assert_eq!(summary["steps"].as_u64(), Some(steps), "{what}");
    let reasons = solve_reasons(dir);
    assert_eq!(reasons.len() as u64, steps, "{what}");
    assert!(
        reasons.iter().all(|r| r == "CONVERGED_RTOL"),
        "{what}: {reasons:?}"
    );
}

#[test]
fn every_preconditioner_solves_with_either_pressure_reference_on_one_and_two_ranks() {
    // Every choice of isph.pressure_solver.pc with both references, 3 steps of the small
    // dipole. The null space fixes p up to a constant, shifted to p = 0 at the centre
    // particle, so its field is the pinned one to the solver's tolerance.
    const STEPS: u64 = 3;
    for ranks in [1, 2] {
        for pc in ["none", "jacobi", "icc", "gamg", "hypre"] {
            let runs = ["pin_center", "nullspace"].map(|reference| {
                let what = format!("{pc}, {reference}, {ranks} ranks");
                let dir = tempfile::tempdir().unwrap();
                let output = small_dipole(
                    ranks,
                    dir.path(),
                    &[
                        "--set",
                        &format!("isph.pressure_solver.pc={pc}"),
                        "--set",
                        &format!("isph.pressure_solver.pressure_reference={reference}"),
                        "--set",
                        &format!("time.max_steps={STEPS}"),
                    ],
                );
                assert!(output.status.success(), "{what}:\n{}", stderr(&output));
                assert_every_solve_converged(dir.path(), STEPS, &what);
                dir
            });
            let (_, _, pinned) = last_snapshot(runs[0].path());
            let (_, _, free) = last_snapshot(runs[1].path());
            assert_eq!((pinned[0], free[0]), (0.0, 0.0), "{pc}, {ranks} ranks");
            // Measured: up to 3e-15 in velocity and 3e-13 in pressure (plain CG).
            let (dv, dp) = relative_differences(runs[0].path(), runs[1].path());
            assert!(
                dv < 1e-12 && dp < 1e-11,
                "{pc}, {ranks} ranks: velocity differs by {dv:e}, pressure by {dp:e} (relative)"
            );
        }
    }
}

#[test]
fn the_multigrid_preconditioners_with_the_null_space_are_built_from_the_pinned_matrix() {
    // The nr = 186 case's solver (null space, warm start) at nr = 64 with the
    // preconditioner built from all of A, on one rank. Built from the singular A, GAMG
    // stopped at step 2 and BoomerAMG at step 7 here, with DIVERGED_INDEFINITE_PC.
    const STEPS: u64 = 8;
    for pc in ["gamg", "hypre"] {
        let dir = tempfile::tempdir().unwrap();
        let pc_choice = format!("isph.pressure_solver.pc={pc}");
        let args = case_args(
            "lamb_oseen_dipole_nr186.toml",
            dir.path(),
            &[],
            &[
                "domain.rings=64",
                "isph.pressure_solver.preconditioner_support=3",
                &pc_choice,
                &format!("time.max_steps={STEPS}"),
            ],
        );
        let output = isph_args(1, &args);
        assert!(output.status.success(), "{pc}:\n{}", stderr(&output));
        assert!(
            stderr(&output).contains("the preconditioner is built from the pinned matrix"),
            "{pc}: {}",
            stderr(&output)
        );
        assert_every_solve_converged(dir.path(), STEPS, pc);
    }
}

#[test]
fn a_reused_preconditioner_gives_the_same_flow_with_fewer_set_ups() {
    // hypre BoomerAMG rebuilt every step, and reused over up to 4 steps (lists with a
    // skin keep the rows of the particles meanwhile); warm start in both. One snapshot
    // interval, since every snapshot ends the lists' life.
    let common = [
        "--set",
        "isph.pressure_solver.pc=hypre",
        "--set",
        "isph.pressure_solver.initial_guess=previous",
        "--set",
        "time.end=2.4",
        "--set",
        "output.interval=2.4",
    ];
    let fresh = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, fresh.path(), &common));
    let reused = tempfile::tempdir().unwrap();
    let mut args = common.to_vec();
    args.extend(["--set", "isph.pressure_solver.reuse_preconditioner_steps=4"]);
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
    let args = ["--set", "isph.pressure_solver.pressure_reference=nullspace"];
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
        let set = format!("isph.pressure_solver.operator={operator}");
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
        &["--set", "isph.pressure_solver.preconditioner_support=2"],
        &[
            "--set",
            "isph.pressure_solver.preconditioner_support=2",
            "--set",
            "isph.pressure_solver.operator=aij",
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
