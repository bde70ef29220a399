//! Output files: snapshot times, and the vorticity diagnostics written.
use crate::common::*;

#[test]
fn runs_last_step_reaches_every_snapshot_time() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, dir.path(), &[]));
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(steps, vec![0.0, 0.4, 0.8]);
}

/// `output.vorticity_interval`: the vorticity is measured at the first step at or past
/// each multiple of it, at each snapshot and at the end, and `nan` in between. The lines
/// it is measured at, and the snapshots' vorticity, are those of a run measuring every
/// step; their energy budget spans the time since the last measurement. (0.07 has no
/// multiple at the snapshots, 0.2 and 0.4, so that those are measured for being
/// snapshots.)
#[test]
fn the_vorticity_measured_at_an_interval_is_that_of_every_step() {
    let (every, sparse) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let overrides = ["domain.rings=32", "time.end=0.4", "output.interval=0.2"];
    let every_overrides = [&overrides[..], &["output.vorticity_interval=0"]].concat();
    run_case(
        1,
        "lamb_oseen_dipole_wcsph.toml",
        every.path(),
        &every_overrides,
    );
    let sparse_overrides = [&overrides[..], &["output.vorticity_interval=0.07"]].concat();
    run_case(
        1,
        "lamb_oseen_dipole_wcsph.toml",
        sparse.path(),
        &sparse_overrides,
    );
    let time = diagnostics(every.path(), "time");
    assert_eq!(time, diagnostics(sparse.path(), "time"));
    assert!(time.len() > 12, "{} steps: too few to skip any", time.len());
    let column = |dir: &tempfile::TempDir, name| diagnostics(dir.path(), name);
    let (energy, enstrophy) = (
        column(&every, "kinetic_energy"),
        column(&every, "enstrophy"),
    );
    let nu = summary(every.path())["nu"].as_f64().unwrap();
    let mut last = 0;
    for k in 0..time.len() {
        let slot = |t: f64| (t / 0.07 + 1e-9).floor();
        let due = k == 0
            || slot(time[k]) > slot(time[last])
            || [0.2, 0.4].iter().any(|t| (time[k] - t).abs() < 1e-12);
        for name in ["x_c", "y_c", "circulation", "enstrophy"] {
            let (whole, part) = (column(&every, name)[k], column(&sparse, name)[k]);
            if due {
                // The same arithmetic on the same state.
                assert_eq!(whole, part, "{name} at step {k}");
            } else {
                assert!(part.is_nan(), "{name} at step {k}: {part}");
            }
        }
        let budget = ["dissipation", "viscous_dissipation"].map(|name| column(&sparse, name)[k]);
        if !due {
            assert!(budget.iter().all(|b| b.is_nan()), "step {k}: {budget:?}");
        }
        if due && k > 0 {
            let [dissipation, viscous] = budget;
            let measured = (energy[last] - energy[k]) / (time[k] - time[last]);
            assert!(
                (dissipation - measured).abs() <= 1e-5 * measured.abs(),
                "step {k}"
            );
            let expected = nu * (enstrophy[last] + enstrophy[k]);
            assert!((viscous - expected).abs() <= 1e-5 * expected, "step {k}");
            last = k;
        }
    }
    let measured = column(&sparse, "y_c")
        .iter()
        .filter(|y| !y.is_nan())
        .count();
    assert!(
        measured < time.len() / 2,
        "{measured} of {} lines",
        time.len()
    );
    let vorticity =
        |dir: &tempfile::TempDir| read_dataset::<f64>(dir.path(), "PointData/vorticity");
    assert_eq!(vorticity(&every), vorticity(&sparse));
}

/// The vorticity diagnostics at t = 0 of the R = 20 dipole (nr = 126, h = 0.211) against
/// the exact Lamb-Oseen pair, ω = e^{-r₊²} - e^{-r₋²}, as the SPH vorticity sees it: that
/// of the field smoothed by the kernel, ω + (h²/4)∇²ω (the operators' unit test checks
/// this on one vortex). Over the half plane x > 0 (the inner disc holds all but e^{-64}):
/// - Γ₊ = π erf 2 exactly; the smoothing adds (h²/4) ∫ ∇²ω = -(h²/4) ∫ ∂ₓω(0, y) dy
///   = -2√π h² e^{-4};
/// - the x-moment is 2π exactly (the part of ω₋ on x > 0 is ω₊'s on x < 0 mirrored),
///   and the smoothing adds (h²/4) ∫ ω(0, y) dy = 0, so x_c = 2π/Γ₊: 2/erf 2 = 2.0094
///   exactly, 2.0113 smoothed;
/// - the enstrophy ½ ∫ ω² = (π/2)(1 - e^{-8}); the smoothing takes (h²/4) ∫ |∇ω|² =
///   (π/2) h² from it, 4.5%.
#[test]
fn the_vorticity_diagnostics_at_the_start_are_the_exact_dipoles_smoothed_by_the_kernel() {
    let dir = tempfile::tempdir().unwrap();
    run_case(
        1,
        "lamb_oseen_dipole.toml",
        dir.path(),
        &["time.max_steps=1", "output.vorticity_interval=0"],
    );
    let start = |name| diagnostics(dir.path(), name)[0];
    let (circulation, x_c, enstrophy) = (start("circulation"), start("x_c"), start("enstrophy"));
    let pi = std::f64::consts::PI;
    // erf 2 by Simpson's rule (error far below 1e-12).
    let intervals = 2000;
    let step = 2.0 / intervals as f64;
    let integrand = |k: usize| (-(k as f64 * step).powi(2)).exp();
    let simpson: f64 = (0..=intervals)
        .map(|k| {
            let weight = if k == 0 || k == intervals {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            weight * integrand(k)
        })
        .sum::<f64>()
        * step
        / 3.0;
    let erf2 = 2.0 / pi.sqrt() * simpson;
    let h2 = (1.33 * 20.0 / 126.0f64).powi(2);
    let expected_circulation = pi * erf2 - 2.0 * pi.sqrt() * h2 * (-4.0f64).exp();
    let expected_x_c = 2.0 * pi / expected_circulation;
    let expected_enstrophy = pi / 2.0 * ((1.0 - (-8.0f64).exp()) - h2);
    // Measured: Γ₊ 3.12499 (3.2e-4 above the smoothed value, 6.1e-4 below the exact),
    // x_c 2.01138 (5.8e-5 above), the enstrophy 1.50478 (3.0e-3 above: 2.0e-3 the
    // smoothing's next term, as the Gaussian's own convolution (π/2)/(1 + h²) has it,
    // and 5.5e-4 the fluid next to the resting wall, whose slip the SPH vorticity sees);
    // the bounds are these and a margin.
    for (name, got, expected, bound) in [
        ("circulation", circulation, expected_circulation, 5e-4),
        ("x_c", x_c, expected_x_c, 1e-4),
        ("enstrophy", enstrophy, expected_enstrophy, 4e-3),
    ] {
        assert!(
            (got / expected - 1.0).abs() < bound,
            "{name} at t = 0: {got} against {expected}"
        );
    }
}
