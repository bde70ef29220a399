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
        "sph.shifting_coefficient=2",
        "isph.time_integration=first_order",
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

/// The leapfrog on the shifted dipole at Re = 5000 (nr = 63, to t = 14): the first-order
/// step's projection loses energy in proportion to Δt (a velocity turned with the flow
/// by projecting it, each step), which at this Re is most of what the scheme removes;
/// the leapfrog's reflection keeps it. Measured on 2 ranks (ICC): lost 11.32% (first
/// order) against 5.81% (from E(0) after the leapfrog's initial projection), the
/// projection's part 0.173 against 0.079; the axial flux +15.6% against +1.8% (the
/// first-order path drifts out of the cores, and shifting's correction brings the axial
/// velocity back with fixed volumes). Bounds: ratios well inside the measured ones.
#[test]
fn the_leapfrog_removes_most_of_the_projections_loss_at_re5000() {
    let [first_order, leapfrog] = [(); 2].map(|_| tempfile::tempdir().unwrap());
    let common = [
        "domain.rings=63",
        "isph.pressure_solver.pc=icc",
        "output.interval=7",
        "sph.shifting=fickian",
        "sph.shifting_coefficient=2",
        "isph.gradient=difference",
    ];
    for (dir, step) in [(&first_order, "first_order"), (&leapfrog, "leapfrog")] {
        let step = format!("isph.time_integration={step}");
        let overrides = [&common[..], &[step.as_str()]].concat();
        run_case(2, "batchelor_dipole_nr126.toml", dir.path(), &overrides);
    }
    let lost = [&first_order, &leapfrog].map(|dir| energy_lost(dir.path()));
    let projection = [&first_order, &leapfrog].map(|dir| projection_loss(dir.path()));
    let flux = [&first_order, &leapfrog].map(|dir| flux_change(dir.path()));
    eprintln!(
        "first order, leapfrog: energy lost {lost:.4?}, by the projection {projection:.4?}; \
         axial flux change {flux:.4?}"
    );
    assert!(lost[1] < 0.7 * lost[0], "lost {lost:?}");
    assert!(
        projection[1] < 0.7 * projection[0],
        "projection {projection:?}"
    );
    assert!(flux[1].abs() < 0.25 * flux[0].abs(), "flux {flux:?}");
    let vmax = diagnostics(leapfrog.path(), "vmax");
    let mut lowest = f64::INFINITY;
    let rise = vmax.iter().fold(0.0f64, |rise, &v| {
        lowest = lowest.min(v);
        rise.max(v / lowest - 1.0)
    });
    eprintln!("leapfrog: largest vmax rise {rise:.4}");
    // The largest particle speed jitters more than the first-order run's (0.72%): the
    // reflection keeps the particle-scale velocity noise that projecting damps each step.
    // Measured 2.09%; bound 5% above.
    assert_unforced(leapfrog.path(), 0.022);
}
