//! Box domains with periodic axes: the Taylor-Green vortex across rank counts and
//! against its exact solution, and what a box refuses.
use crate::common::*;

#[test]
fn taylor_green_gives_the_same_particles_on_one_two_and_three_ranks() {
    // 50 x 50 to t = 0.1, before the particles along the stagnation lines disorder
    // (which then amplifies the solver's differences): on 1 rank one rank holds the
    // whole periodic width, on 2 and 3 the ranks' regions meet on the seams (the
    // Hilbert curve halves the square).
    let overrides = ["time.end=0.1", "output.interval=0.1"];
    let (dirs, differences) = compare_rank_counts("taylor_green.toml", &overrides);
    for (dv, dp) in differences {
        // As for the dipole: CG to rtol 1e-13 with different block preconditioners.
        assert!(dv < 1e-8, "velocity differs by {dv:e} (relative)");
        assert!(dp < 1e-7, "pressure differs by {dp:e} (relative)");
    }
    assert_eq!(*diagnostics(dirs[2].path(), "time").last().unwrap(), 0.1);
}

#[test]
fn taylor_green_starts_as_the_exact_field_and_decays_with_it() {
    let dir = tempfile::tempdir().unwrap();
    run_case(
        2,
        "taylor_green.toml",
        dir.path(),
        &["time.end=0.1", "output.interval=0.1"],
    );
    let (time, energy, exact) = (
        diagnostics(dir.path(), "time"),
        diagnostics(dir.path(), "kinetic_energy"),
        diagnostics(dir.path(), "exact_kinetic_energy"),
    );
    // On the square lattice ½ Σ m |v|² is the exact ¼ρL² to round-off (the lattice's
    // sums of cos² sin² are exact), and the exact energy decays as exp(-16π²νt).
    assert!((energy[0] - 0.25).abs() < 1e-14, "{}", energy[0]);
    let last = time.len() - 1;
    let expected = 0.25 * (-16.0 * std::f64::consts::PI.powi(2) * 0.01 * time[last]).exp();
    assert!((exact[last] - expected).abs() < 1e-14);
    // Before the particles along the separatrices disorder (t < 0.15), measured at
    // t = 0.1 (2 ranks, the case's shifting): L∞ 0.651%, L1 0.425%, E/Eₑ - 1 = -0.551%.
    // Bounds: a tenth above each.
    let (linf, l1) = (
        diagnostics(dir.path(), "velocity_linf_error"),
        diagnostics(dir.path(), "velocity_l1_error"),
    );
    assert_eq!((linf[0], l1[0]), (0.0, 0.0));
    assert!(linf[last] < 0.0072, "L∞ {:e}", linf[last]);
    assert!(l1[last] < 0.0047, "L1 {:e}", l1[last]);
    let energy_error = energy[last] / exact[last] - 1.0;
    assert!(energy_error.abs() < 0.0061, "E/Eₑ - 1 = {energy_error:e}");
}

#[test]
fn a_box_refuses_what_it_cannot_be_with_one_line() {
    for (case_file, set, expected) in [
        (
            "taylor_green.toml",
            "domain.spacing=0.03",
            "nearest lengths that fit are 0.99 and 1.02",
        ),
        ("taylor_green.toml", "domain.wall=far_field", "domain.wall"),
        (
            "taylor_green.toml",
            "flow.kind=lamb_oseen_dipole",
            "this domain is a box",
        ),
        (
            "taylor_green.toml",
            "domain.radius=3",
            "give one kind of domain",
        ),
        (
            "taylor_green.toml",
            "domain.periodic=[true]",
            "one per axis",
        ),
        (
            "taylor_green.toml",
            "domain.periodic=[true,false]",
            "periodic along every axis",
        ),
        (
            "taylor_green.toml",
            "domain.upper=[0.06,0.06]",
            "must exceed twice",
        ),
        (
            "lamb_oseen_dipole.toml",
            "flow.kind=taylor_green",
            "this domain is a disc",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let output = isph(
            1,
            &[
                case(case_file).to_str().unwrap(),
                "-o",
                dir.path().to_str().unwrap(),
                "--set",
                set,
            ],
        );
        assert_eq!(output.status.code(), Some(1), "{set}");
        let text = stderr(&output);
        let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
        assert!(
            errors.len() == 1 && errors[0].contains(expected),
            "{set}: {text}"
        );
        assert!(
            std::fs::read_dir(dir.path()).unwrap().next().is_none(),
            "{set}: something was written"
        );
    }
}
