//! The kernel-gradient-corrected projection (`sph.gradient = "corrected"`): what it does
//! at Re = 5000. Its rank agreement and resume are checked with the incremental
//! projections (`projection`), WCSPH's refusal in `bad_input`.
use crate::common::*;

/// The share of the kinetic energy lost by the end of a run.
fn energy_lost(dir: &std::path::Path) -> f64 {
    let energy = diagnostics(dir, "kinetic_energy");
    1.0 - energy.last().unwrap() / energy[0]
}

#[test]
fn the_corrected_projection_dissipates_less_at_re5000() {
    // The shifted Batchelor dipole at Re = 5000, nr = 63, to t = 14: the plain
    // difference-form projection removes the divergence that the disordered lattice
    // gives the shear flow (its share of the lost energy is 4-10 times viscosity's); the
    // corrected one sees none for a linear field, so less energy goes.
    let (plain, corrected) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let common = [
        "domain.rings=63",
        "solver.pc=icc",
        "output.interval=7",
        "sph.shifting=fickian",
    ];
    run_case(2, "batchelor_dipole_nr126.toml", plain.path(), &common);
    run_case(
        2,
        "batchelor_dipole_nr126.toml",
        corrected.path(),
        &[&common[..], &["sph.gradient=corrected"]].concat(),
    );
    let (lost_plain, lost_corrected) = (energy_lost(plain.path()), energy_lost(corrected.path()));
    let projection = |dir: &std::path::Path| -> f64 {
        let (stage, dt) = (
            diagnostics(dir, "projection_dissipation"),
            diagnostics(dir, "dt"),
        );
        stage.iter().zip(&dt).skip(1).map(|(d, dt)| d * dt).sum()
    };
    let (projection_plain, projection_corrected) =
        (projection(plain.path()), projection(corrected.path()));
    eprintln!(
        "energy lost: plain {lost_plain:.4}, corrected {lost_corrected:.4}; by the \
         projection {projection_plain:.4}, {projection_corrected:.4}"
    );
    assert!(
        lost_corrected < lost_plain - 0.015,
        "lost {lost_corrected} against {lost_plain}"
    );
    assert!(projection_corrected < 0.8 * projection_plain);
    // Still an unforced flow: the energy falls at every step, vmax does not climb.
    let energy = diagnostics(corrected.path(), "kinetic_energy");
    assert!(energy.windows(2).all(|pair| pair[1] <= pair[0]));
    let mut lowest = f64::INFINITY;
    for v in diagnostics(corrected.path(), "vmax") {
        lowest = lowest.min(v);
        assert!(
            v / lowest - 1.0 < 0.01,
            "vmax {v} rose above its low {lowest}"
        );
    }
    // The dipole's path is the plain run's within the lattice's jitter.
    let y_c = |dir: &std::path::Path| *diagnostics(dir, "y_c").last().unwrap();
    assert!((y_c(corrected.path()) - y_c(plain.path())).abs() < 0.03);
}
