//! The incremental pressure projections (`isph.projection = "incremental"` and
//! `"incremental_filtered"`): the same isolated-vortex decay, rank counts, and resume to
//! the bit (the previous pressure is state they carry over the step), the latter also
//! with the corrected operators (`isph.gradient = "corrected"`); and the
//! density-invariance source (`isph.density_relaxation`), whose reference concentration
//! is state too. WCSPH's refusals are in `bad_input`.
use crate::common::*;
use crate::resume_and_stop::whole_and_resumed_runs;

#[test]
fn projection_options_agree_over_ranks_and_resume_to_the_bit_on_one_rank() {
    // The two increments, the filtered one with the corrected operators
    // (`isph.gradient`), whose Mₐ⁻¹ is the step's own, and the density source with
    // shifting, whose reference is each particle's concentration at t = 0.
    for options in [
        &["isph.projection=incremental"][..],
        &["isph.projection=incremental_filtered"],
        &[
            "isph.projection=incremental_filtered",
            "isph.gradient=corrected",
        ],
        &["isph.density_relaxation=0.1", "sph.shifting=fickian"],
        // The leapfrog's velocities are those of the half steps, and its start (the
        // initial projection and half kick) is a new run's only.
        &["isph.time_integration=leapfrog", "sph.shifting=fickian"],
    ] {
        let name = options.join(" ");
        let overrides = [
            options,
            &["domain.rings=32", "time.end=0.8", "output.interval=0.4"],
        ]
        .concat();
        let (_, differences) = compare_rank_counts("lamb_oseen_dipole.toml", &overrides);
        for (dv, dp) in differences {
            assert!(dv < 1e-8, "{name}: velocity differs by {dv:e} (relative)");
            assert!(dp < 1e-7, "{name}: pressure differs by {dp:e} (relative)");
        }
        // With the implicit viscous step too, whose solver starts from vⁿ.
        let extra = [options, &["isph.viscous_step=crank_nicolson"]].concat();
        let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 1, 48, 1.0, &extra);
        assert!(dv == 0.0 && dp == 0.0, "{name}, 1 rank: {dv:e}, {dp:e}");
    }
}

/// The isolated Lamb-Oseen vortex's vmax error at t = 2 against the exact decay, with
/// `options`: R = 10, nr = 60, Morris, 2 ranks (as the standard projection's test).
fn vmax_error(options: &[&str]) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let overrides = [
        &["domain.radius=10", "domain.rings=60", "time.end=2"],
        options,
    ]
    .concat();
    run_case(2, "lamb_oseen_vortex.toml", dir.path(), &overrides);
    let vmax = *diagnostics(dir.path(), "vmax").last().unwrap();
    let exact = isph::physics::flows::lamb_oseen_exact_vmax(0.5, std::f64::consts::PI / 100.0, 2.0);
    vmax / exact - 1.0
}

#[test]
fn the_incremental_projection_keeps_the_exact_vortex_decay() {
    let standard = vmax_error(&["isph.projection=standard"]);
    for projection in ["incremental", "incremental_filtered"] {
        let incremental = vmax_error(&[&format!("isph.projection={projection}")]);
        eprintln!(
            "vmax error: standard {:.3}%, {projection} {:.3}%",
            100.0 * standard,
            100.0 * incremental
        );
        // Measured: standard −0.685%, both increments −0.636%. Bounds: the error 5% above
        // it, and its change from the standard projection's 0.05 points above the
        // measured 0.049 (a difference of two errors, which the first bound already holds).
        assert!(incremental.abs() < 0.0067, "{projection}: {incremental}");
        assert!(
            (incremental - standard).abs() < 0.001,
            "{projection}: {incremental} against {standard}"
        );
    }
}

/// The leapfrog (`isph.time_integration = "leapfrog"`) on the same vortex: the first-order
/// step's projection takes a share of the speed each step (the loss of a velocity turned
/// only by projecting it); the leapfrog's reflection turns it at its length.
#[test]
fn the_leapfrog_keeps_the_exact_vortex_decay_closer() {
    // Measured: first order −0.685%, leapfrog −0.207%.
    let first_order = vmax_error(&[]);
    let leapfrog = vmax_error(&["isph.time_integration=leapfrog"]);
    eprintln!(
        "vmax error: first order {:.3}%, leapfrog {:.3}%",
        100.0 * first_order,
        100.0 * leapfrog
    );
    assert!(
        leapfrog.abs() < 0.5 * first_order.abs(),
        "{leapfrog} against {first_order}"
    );
}
