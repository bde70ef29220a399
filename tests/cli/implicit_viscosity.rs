//! The implicit viscous step (`isph.viscous_step = "implicit" | "crank_nicolson"`): the
//! exact vortex decay at steps past the viscous limit, every model; rank counts; the
//! `-viscous_` options prefix of its solver (WCSPH's refusal is in `bad_input`).
use crate::common::*;

/// Steps, limits met and vmax at t = 2 relative to the exact decay, of the isolated
/// Lamb-Oseen vortex at Re = 5 (R = 10, nr = 40, 2 ranks), where the explicit step is
/// limited by viscosity.
fn low_reynolds_vortex(model: &str, viscosity: &str) -> (usize, Vec<String>, f64) {
    let dir = tempfile::tempdir().unwrap();
    let (model, viscosity) = (
        format!("sph.viscosity={model}"),
        format!("isph.viscous_step={viscosity}"),
    );
    let overrides = [
        "domain.radius=10",
        "domain.rings=40",
        "flow.reynolds=5",
        "time.end=2",
        &model,
        &viscosity,
    ];
    run_case(2, "lamb_oseen_vortex.toml", dir.path(), &overrides);
    let vmax = *diagnostics(dir.path(), "vmax").last().unwrap();
    let nu = 2.0 * std::f64::consts::PI * 0.5 / 5.0;
    let exact = isph::physics::flows::lamb_oseen_exact_vmax(0.5, nu, 2.0);
    let text = std::fs::read_to_string(dir.path().join("diagnostics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = header.iter().position(|c| *c == "dt_limit").unwrap();
    let limits: Vec<String> = lines
        .skip(1)
        .map(|line| line.split(',').nth(column).unwrap().to_string())
        .collect();
    (limits.len(), limits, vmax / exact - 1.0)
}

#[test]
fn implicit_steps_past_the_viscous_limit_follow_the_exact_vortex_decay() {
    // Bounds on the vmax error's change from the explicit run's (0.059%, 2.085%, 0.916%),
    // 5% above the measured: Crank-Nicolson 0.123, 0.051 and 0.108 points, backward Euler
    // 1.056, 0.984 and 1.090 points (it damps less than the exact exponential over a long
    // step).
    for (model, crank_nicolson, implicit) in [
        ("morris", 0.0013, 0.0111),
        ("monaghan_cleary", 0.00054, 0.0104),
        ("takeda", 0.00114, 0.0115),
    ] {
        let (explicit_steps, explicit_limits, explicit) = low_reynolds_vortex(model, "explicit");
        assert!(explicit_limits.iter().all(|l| l == "viscous"), "{model}");
        for (viscosity, bound) in [("crank_nicolson", crank_nicolson), ("implicit", implicit)] {
            let (steps, limits, error) = low_reynolds_vortex(model, viscosity);
            eprintln!(
                "{model} {viscosity}: {steps} steps (explicit {explicit_steps}), vmax error \
                 {:.3}% (explicit {:.3}%)",
                100.0 * error,
                100.0 * explicit
            );
            assert!(
                limits.iter().all(|l| l != "viscous"),
                "{model} {viscosity}: {limits:?}"
            );
            // Measured: 13 steps against 92.
            assert!(
                4 * steps <= explicit_steps,
                "{model} {viscosity}: {steps} steps"
            );
            assert!(
                (error - explicit).abs() < bound,
                "{model} {viscosity}: vmax error {error} against the explicit {explicit}"
            );
        }
    }
}

#[test]
fn the_block_system_gives_the_same_particles_on_one_two_and_three_ranks() {
    // Monaghan-Cleary-Gingold couples the components: one block system per step.
    let overrides = [
        "domain.rings=32",
        "time.end=0.8",
        "output.interval=0.4",
        "sph.viscosity=monaghan_cleary",
        "isph.viscous_step=crank_nicolson",
    ];
    let (dirs, differences) = compare_rank_counts("lamb_oseen_dipole.toml", &overrides);
    for (dv, dp) in differences {
        // Two CG solves a step, each to its tolerance on a differently split matrix.
        assert!(dv < 1e-8, "velocity differs by {dv:e} (relative)");
        assert!(dp < 1e-7, "pressure differs by {dp:e} (relative)");
    }
    let summary = summary(dirs[1].path());
    let iterations = summary["viscous_mean_ksp_iterations"].as_f64().unwrap();
    assert!(iterations > 0.0 && iterations < 50.0, "{iterations}");
    assert!(summary["viscous_max_true_residual"].as_f64().unwrap() < 1e-9);
    assert!(summary["seconds"]["viscous"].as_f64().unwrap() > 0.0);
}

/// The small dipole with the implicit viscous step and `petsc` options, in a fresh
/// directory (returned with the output).
fn implicit_dipole(petsc: &[&str]) -> (tempfile::TempDir, std::process::Output) {
    let dir = tempfile::tempdir().unwrap();
    let args = [&["--set", "isph.viscous_step=implicit", "--"][..], petsc].concat();
    let output = small_dipole(2, dir.path(), &args);
    (dir, output)
}

#[test]
fn the_viscous_solver_reads_its_own_prefixed_options() {
    // One iteration to an unreachable tolerance: the viscous solve, not the pressure's,
    // fails, with the reason and the prefix named.
    let (_dir, output) =
        implicit_dipole(&["-viscous_ksp_max_it", "1", "-viscous_ksp_rtol", "1e-14"]);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let text = stderr(&output);
    assert!(
        text.contains("implicit viscous solve") && text.contains("DIVERGED_ITS"),
        "{text}"
    );
    // An unusable viscous option fails before the first step.
    let (_dir, output) = implicit_dipole(&["-viscous_pc_type", "no_such_pc"]);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let text = stderr(&output);
    assert!(
        text.contains("-viscous_") && text.contains("no_such_pc"),
        "{text}"
    );
    // The pressure's options do not reach the viscous solver: the pressure solve alone
    // is loosened, and the run finishes with the viscous solves at their tolerance.
    let (dir, output) = implicit_dipole(&["-pressure_ksp_rtol", "1e-6"]);
    assert_success(&output);
    assert!(
        summary(dir.path())["viscous_max_true_residual"]
            .as_f64()
            .unwrap()
            < 1e-9
    );
}
