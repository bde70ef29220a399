//! Flow results: agreement between rank counts, the dipole's descent, Lamb-Oseen decay,
//! still fluid and WCSPH physics.
use crate::common::*;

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
/// vortex (R = 10, nr = 60, 2 ranks), with the paper's Gaussian kernel.
fn vortex_decay_error(scheme: &str, model: &str) -> f64 {
    vortex_decay_error_with(scheme, model, "gaussian")
}

/// [`vortex_decay_error`] with the kernel `kernel`.
fn vortex_decay_error_with(scheme: &str, model: &str, kernel: &str) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let (scheme, model) = (format!("scheme={scheme}"), format!("sph.viscosity={model}"));
    let kernel = format!("sph.kernel={kernel}");
    let overrides = [
        "domain.radius=10",
        "domain.rings=60",
        "time.end=2",
        &scheme,
        &model,
        &kernel,
    ];
    run_case(2, "lamb_oseen_vortex.toml", dir.path(), &overrides);
    let vmax = *diagnostics(dir.path(), "vmax").last().unwrap();
    let exact = isph::physics::flows::lamb_oseen_exact_vmax(0.5, std::f64::consts::PI / 100.0, 2.0);
    eprintln!(
        "{scheme} {model} {kernel}: vmax error {:+.4}%",
        100.0 * (vmax / exact - 1.0)
    );
    (vmax - exact).abs() / exact
}

#[test]
fn lamb_oseen_vortex_decays_as_the_exact_solution_with_morris() {
    let error = vortex_decay_error("isph", "morris");
    // Measured −0.685% (2 ranks); bound 5% above it. The guards of the headline numbers
    // in `accuracy` run this vortex to t = 14.
    assert!(
        error < 0.0072,
        "ISPH Morris vmax off by {:.2}%",
        100.0 * error
    );
}

#[test]
fn every_kernel_decays_the_lamb_oseen_vortex_as_the_exact_solution_in_both_schemes() {
    // Measured (2 ranks, h/dx = 1.33, Morris): ISPH quintic spline −0.703%, Wendland C2
    // −0.563%, C4 −0.587% (the Gaussian −0.685%, above); WCSPH −0.621%, −0.193%,
    // +0.837% (the Gaussian −0.599%). Bounds: 0.05 points above each (WCSPH's start-up
    // ringing moves its value at a fixed time by a few hundredths of a point).
    for (scheme, kernel, bound) in [
        ("isph", "quintic_spline", 0.0075),
        ("isph", "wendland_c2", 0.0061),
        ("isph", "wendland_c4", 0.0064),
        ("wcsph", "quintic_spline", 0.0067),
        ("wcsph", "wendland_c2", 0.0024),
        ("wcsph", "wendland_c4", 0.0089),
    ] {
        let error = vortex_decay_error_with(scheme, "morris", kernel);
        assert!(
            error < bound,
            "{scheme} {kernel}: vmax off by {:.3}%",
            100.0 * error
        );
    }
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
    // Measured: Morris −0.599%, Monaghan-Cleary −0.065%, Takeda −0.182% (2 ranks).
    // Bounds: each 0.03 points above, as t = 2 is within the start-up's sound ringing
    // (the vortex at R = 20, nr = 63: −0.52% at t = 1.1, +0.01% at 2.3), whose phase moves
    // the value at a fixed time by a few hundredths of a point without changing the decay.
    for (model, bound) in [
        ("morris", 0.0063),
        ("monaghan_cleary", 0.00095),
        ("takeda", 0.0022),
    ] {
        let error = vortex_decay_error("wcsph", model);
        assert!(
            error < bound,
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
    // Every step reports its terms' powers.
    let stages = diagnostics(dirs[1].path(), "pressure_stage_dissipation");
    assert!(stages[1..].iter().all(|d| d.is_finite()), "{stages:?}");
}

/// The losses of WCSPH's viscous and pressure terms add up to the step's measured loss
/// (the pressure term's is the rest of the loss the scheme counts, against the one the
/// measure stage counts), the viscous term takes what 2ν·enstrophy says viscosity does
/// (to the discretisation's error), and the run's energy budget is the one the
/// diagnostics give.
#[test]
fn wcsph_step_loss_splits_into_its_viscous_and_pressure_terms() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let case = case("lamb_oseen_dipole_wcsph.toml");
    assert_success(&isph(
        2,
        &[
            case.to_str().unwrap(),
            "-o",
            out,
            "--set",
            "domain.rings=32",
            "--set",
            "time.end=0.5",
            "--set",
            "output.interval=0.25",
            "--set",
            "output.vorticity_interval=0",
        ],
    ));
    let column = |name| diagnostics(dir.path(), name);
    let (total, viscous, pressure) = (
        column("dissipation"),
        column("viscous_stage_dissipation"),
        column("pressure_stage_dissipation"),
    );
    assert!(total.len() > 20);
    for k in 1..total.len() {
        // The columns are written to 7 digits.
        let parts = viscous[k] + pressure[k];
        assert!(
            (total[k] - parts).abs() <= 2e-6 * total[k].abs(),
            "step {k}: dissipation {} against terms {} + {}",
            total[k],
            viscous[k],
            pressure[k]
        );
        // −Σ m v·Π against 2νZ = ν∫|ω|² with the SPH vorticity: measured 1.258-1.269 at
        // nr = 32, 1.065-1.072 at nr = 63 (the excess falls as Δp²); bound 1.30.
        let ratio = viscous[k] / column("viscous_dissipation")[k];
        assert!(
            (1.0..1.30).contains(&ratio),
            "step {k}: the viscous term removes {ratio} times 2ν·enstrophy"
        );
    }
    // The budget of summary.json from the diagnostics: E(0) − E(t), and 2ν∫Z dt as the
    // sum of the steps' 2ν<Z> Δt (written to 7 digits).
    let (energy, dt, viscous_rate) = (
        column("kinetic_energy"),
        column("dt"),
        column("viscous_dissipation"),
    );
    let viscous_loss: f64 = (1..dt.len()).map(|k| viscous_rate[k] * dt[k]).sum();
    let budget = &summary(dir.path())["energy_budget"];
    let share = |key: &str| budget[key].as_f64().unwrap();
    assert!((share("lost") - (1.0 - energy.last().unwrap() / energy[0])).abs() < 1e-6);
    assert!((share("viscous") - viscous_loss / energy[0]).abs() < 1e-6);
    assert!((share("scheme") - (share("lost") - share("viscous"))).abs() < 1e-12);
    // At Re = 100 viscosity takes most of the loss: no warning.
    assert!(summary(dir.path())["own_dissipation"].is_null());
}

/// The stages' losses of an ISPH step add up to the measured loss of the step (no
/// shifting), on 2 ranks; viscosity takes energy, and so does the projection here.
#[test]
fn isph_step_loss_splits_into_its_viscous_and_pressure_stages() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, dir.path(), &[]));
    let column = |name| diagnostics(dir.path(), name);
    let (total, viscous, projection) = (
        column("dissipation"),
        column("viscous_stage_dissipation"),
        column("pressure_stage_dissipation"),
    );
    assert!(total[0].is_nan() && projection[0].is_nan());
    assert!(total.len() > 3);
    for k in 1..total.len() {
        // The columns are written to 7 digits.
        let parts = viscous[k] + projection[k];
        assert!(
            (total[k] - parts).abs() <= 2e-6 * total[k].abs(),
            "step {k}: dissipation {} against stages {} + {}",
            total[k],
            viscous[k],
            projection[k]
        );
        assert!(viscous[k] > 0.0 && projection[k] > 0.0, "step {k}");
    }
}
