//! What the projection's options do at Re = 5000: the kernel-gradient-corrected
//! operators (`isph.gradient = "corrected"`) and the density-invariance source
//! (`isph.density_relaxation`). Their rank agreement and resume are checked with the
//! incremental projections (`projection`), WCSPH's refusals in `bad_input`.
use crate::common::*;
use std::path::Path;

/// The share of the kinetic energy lost by the end of a run.
fn energy_lost(dir: &Path) -> f64 {
    let energy = diagnostics(dir, "kinetic_energy");
    1.0 - energy.last().unwrap() / energy[0]
}

/// The energy the pressure stages removed over the run.
fn projection_loss(dir: &Path) -> f64 {
    let (stage, dt) = (
        diagnostics(dir, "pressure_stage_dissipation"),
        diagnostics(dir, "dt"),
    );
    stage.iter().zip(&dt).skip(1).map(|(d, dt)| d * dt).sum()
}

/// The relative change of the axial flux Σ V v_z over the run.
fn flux_change(dir: &Path) -> f64 {
    let flux = diagnostics(dir, "axial_flux");
    flux.last().unwrap() / flux[0] - 1.0
}

/// Still an unforced flow: the energy falls at every step and vmax never climbs more
/// than `tolerance` above its lowest value so far.
fn assert_unforced(dir: &Path, tolerance: f64) {
    let energy = diagnostics(dir, "kinetic_energy");
    assert!(energy.windows(2).all(|pair| pair[1] <= pair[0]));
    let mut lowest = f64::INFINITY;
    for v in diagnostics(dir, "vmax") {
        lowest = lowest.min(v);
        assert!(
            v / lowest - 1.0 < tolerance,
            "vmax {v} rose above its low {lowest}"
        );
    }
}

#[test]
fn the_corrected_projection_and_the_density_source_dissipate_less_at_re5000() {
    // The shifted Batchelor dipole at Re = 5000, nr = 63, to t = 14.
    let [plain, corrected, relaxed] = [(); 3].map(|_| tempfile::tempdir().unwrap());
    let common = [
        "domain.rings=63",
        "isph.pressure_solver.pc=icc",
        "output.interval=7",
        "sph.shifting=fickian",
    ];
    let case = "batchelor_dipole_nr126.toml";
    run_case(2, case, plain.path(), &common);
    run_case(
        2,
        case,
        corrected.path(),
        &[&common[..], &["isph.gradient=corrected"]].concat(),
    );
    run_case(
        2,
        case,
        relaxed.path(),
        &[&common[..], &["isph.density_relaxation=0.1"]].concat(),
    );
    let lost = [&plain, &corrected, &relaxed].map(|dir| energy_lost(dir.path()));
    let projection = [&plain, &corrected, &relaxed].map(|dir| projection_loss(dir.path()));
    let flux = [&plain, &corrected, &relaxed].map(|dir| flux_change(dir.path()));
    eprintln!(
        "plain, corrected, density source: energy lost {lost:.4?}, by the projection \
         {projection:.4?}; axial flux change {flux:.4?}"
    );
    // The plain difference-form projection removes the divergence that the disordered
    // lattice gives the shear flow (its share of the lost energy is 4-10 times
    // viscosity's); the corrected one sees none for a linear field, so less energy goes.
    assert!(
        lost[1] < lost[0] - 0.015,
        "lost {} against {}",
        lost[1],
        lost[0]
    );
    assert!(projection[1] < 0.8 * projection[0]);
    // The plain run's own loss is several times the viscous one: the run says so.
    let warned = &summary(plain.path())["own_dissipation"];
    assert!(
        warned["scheme"].as_f64().unwrap() > warned["viscous"].as_f64().unwrap(),
        "{warned}"
    );
    assert_unforced(corrected.path(), 0.01);
    // The divergence-free projection lets the particles drift apart in the swirling
    // cores (their concentration falls), carrying axial velocity and vorticity out; the
    // density source holds them at their spacing: less energy lost (part of it the
    // source's own work on the flow, docs/validation.md), and the axial flux that
    // shifting's correction makes of the drift mostly kept.
    assert!(
        lost[2] < lost[0] - 0.03,
        "lost {} against {}",
        lost[2],
        lost[0]
    );
    assert!(
        flux[2].abs() < 0.6 * flux[0].abs(),
        "flux {} against {}",
        flux[2],
        flux[0]
    );
    // The peak speed keeps the particle-scale jitter of a maximum over particles.
    assert_unforced(relaxed.path(), 0.02);
    // The dipole's path is the plain run's within the lattice's jitter.
    let y_c = |dir: &Path| *diagnostics(dir, "y_c").last().unwrap();
    for dir in [&corrected, &relaxed] {
        assert!((y_c(dir.path()) - y_c(plain.path())).abs() < 0.03);
    }
}
