//! Particle shifting (`sph.shifting`): what it must fix at Re = 5000, what it must keep at
//! Re = 100, and that it is consistent over ranks and resume.
use crate::common::*;
use crate::resume_and_stop::whole_and_resumed_runs;

/// The largest rise of vmax above its lowest value so far: an unforced dipole's vmax can
/// only decay (and barely does at Re = 5000).
fn largest_vmax_rise(dir: &std::path::Path) -> f64 {
    let mut lowest = f64::INFINITY;
    let mut rise = 0.0f64;
    for v in diagnostics(dir, "vmax") {
        lowest = lowest.min(v);
        rise = rise.max(v / lowest - 1.0);
    }
    rise
}

#[test]
fn shifting_keeps_the_re5000_dipole_from_gaining_speed() {
    // The Batchelor dipole at Re = 5000, nr = 63, ISPH. Without shifting vmax climbs 2%
    // above its low by t = 8.5 (9% by t = 14; at nr = 126 45%) as the sheared lattice's
    // noise feeds the flow; with the Fickian shift it decays to t = 14, within the 1% that
    // the largest particle speed of a coarse lattice jitters by.
    let (unshifted, shifted) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // The first-order step with the paper's shift (the case file's leapfrog and stronger
    // shift are `re5000_projection`'s and `accuracy`'s).
    let common = [
        "domain.rings=63",
        "isph.pressure_solver.pc=icc",
        "output.interval=7",
        "isph.time_integration=first_order",
        "sph.shifting_coefficient=2",
    ];
    run_case(
        2,
        "batchelor_dipole_nr126.toml",
        unshifted.path(),
        &[&common[..], &["sph.shifting=none", "time.end=8.5"]].concat(),
    );
    run_case(
        2,
        "batchelor_dipole_nr126.toml",
        shifted.path(),
        &[&common[..], &["sph.shifting=fickian", "time.end=14"]].concat(),
    );
    let (rise_unshifted, rise_shifted) = (
        largest_vmax_rise(unshifted.path()),
        largest_vmax_rise(shifted.path()),
    );
    eprintln!("vmax rise: unshifted {rise_unshifted:.4}, shifted {rise_shifted:.4}");
    assert!(
        rise_unshifted > 0.015,
        "the unshifted run must show the fault"
    );
    assert!(rise_shifted < 0.01, "shifted vmax rose by {rise_shifted}");
    let energy = diagnostics(shifted.path(), "kinetic_energy");
    assert!(energy
        .windows(2)
        .all(|pair| pair[1] <= pair[0] * (1.0 + 1e-4)));
    assert!(summary(shifted.path())["energy_gain"].is_null());
    // The dipole keeps its width and travels on. The expected values are the exact flow's,
    // from the free-space reference at Re = 100 (data/reference/):
    // - x_c: the half plane's impulse Γ₊ x_c = Γ x₀ = 2π is conserved (the reference keeps
    //   it to 1e-6) and the wall does not move x_c (docs/validation.md, "The wall"); Γ₊
    //   loses 7.2% through x = 0 by t = 14 at Re = 100, less than 0.15% with fifty times
    //   less viscosity, so x_c(14) is the initial 2.0094 raised by at most 0.15%: 2.011.
    // - y_c: the reference's initial speed 0.1234, slowed by less than 1.5% by t = 14 as
    //   the cores grow by 4νt = 0.035 (at Re = 100 by 12% at t = 7, 4νt = 0.28), carries the
    //   dipole 1.715 in free space; the wall's image flow, μ/R² = 0.005 against the motion
    //   (the reference's README), holds it back by 0.07: −1.645, uncertain by about 0.02.
    // Measured at nr = 63: x_c(14) = 2.0337 (+0.023, of which +0.010 the kernel's smoothing
    // at t = 0) and y_c(14) = −1.6180 (0.027 behind).
    let (x_c, y_c) = (
        *diagnostics(shifted.path(), "x_c").last().unwrap(),
        *diagnostics(shifted.path(), "y_c").last().unwrap(),
    );
    eprintln!("x_c(14) = {x_c:.4}, y_c(14) = {y_c:.4}");
    assert!((x_c - 2.011).abs() < 0.03, "x_c(14) = {x_c}");
    assert!((y_c + 1.645).abs() < 0.05, "y_c(14) = {y_c}");
}

#[test]
fn shifted_runs_agree_over_ranks_and_resume_to_the_bit_on_one_rank() {
    // ISPH (lists of every pair) and WCSPH (each pair once) both plan the shift; the
    // axial velocity and WCSPH's density take its Taylor correction.
    let overrides = [
        "sph.shifting=fickian",
        "flow.kind=batchelor_dipole",
        "domain.rings=32",
        "time.end=0.8",
        "output.interval=0.4",
    ];
    for (case_file, bound) in [
        ("lamb_oseen_dipole.toml", 1e-8),
        ("lamb_oseen_dipole_wcsph.toml", 1e-12),
    ] {
        let (_, differences) = compare_rank_counts(case_file, &overrides);
        for (dv, _) in differences {
            assert!(
                dv < bound,
                "{case_file}: velocity differs by {dv:e} (relative)"
            );
        }
    }
    let shifted = ["sph.shifting=fickian", "flow.kind=batchelor_dipole"];
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 1, 48, 1.0, &shifted);
    assert!(dv == 0.0 && dp == 0.0, "ISPH, 1 rank: {dv:e}, {dp:e}");
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole_wcsph.toml", 1, 32, 0.4, &shifted);
    assert!(dv == 0.0 && dp == 0.0, "WCSPH, 1 rank: {dv:e}, {dp:e}");
}
