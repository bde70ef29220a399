//! The axial velocity of the Batchelor flows (section VII): exact decay of an isolated
//! Batchelor vortex, no effect on the in-plane motion, rank agreement, resume, and the
//! conserved axial flux.
use crate::common::*;
use crate::resume_and_stop::whole_and_resumed_runs;

/// The exact axial velocity of a Batchelor vortex: W e^{-r²/(1+4νt)}/(1 + 4νt).
fn exact_axial(w: f64, nu: f64, r: f64, t: f64) -> f64 {
    let spread = 1.0 + 4.0 * nu * t;
    w * (-r * r / spread).exp() / spread
}

/// Positions and axial velocities of the last snapshot's fluid particles.
fn last_axial_field(dir: &std::path::Path) -> Vec<([f64; 3], f64)> {
    let counts: Vec<i64> = read_dataset(dir, "NumberOfPoints");
    let offsets: Vec<i64> = read_dataset(dir, "Steps/PointOffsets");
    let (start, n) = (
        *offsets.last().unwrap() as usize,
        *counts.last().unwrap() as usize,
    );
    let points: Vec<f64> = read_dataset(dir, "Points");
    let velocity: Vec<f64> = read_dataset(dir, "PointData/velocity");
    let boundary: Vec<u8> = read_dataset(dir, "PointData/boundary");
    (start..start + n)
        .filter(|&i| boundary[i] == 0)
        .map(|i| {
            (
                [points[3 * i], points[3 * i + 1], points[3 * i + 2]],
                velocity[3 * i + 2],
            )
        })
        .collect()
}

#[test]
fn an_isolated_batchelor_vortex_keeps_the_exact_axial_decay_in_every_model_and_scheme() {
    // nr = 63, h/dx = 1.33 to t = 2, W = 1, Re = 100: the peak falls to 1/(1 + 8ν) = 0.799.
    // The coarse lattice (h = 0.42 against the core radius 1) decays it too slowly, by
    // 3-6% of the peak; at nr = 126 by 1.1-2.8% (docs/validation.md). Bounds: the nr = 63
    // errors with a quarter of margin.
    let (w, t) = (1.0, 2.0);
    for (scheme, model, peak_bound, profile_bound) in [
        ("isph", "morris", 0.05, 0.05),
        ("isph", "monaghan_cleary", 0.05, 0.05),
        ("isph", "takeda", 0.075, 0.075),
        ("wcsph", "morris", 0.04, 0.04),
        ("wcsph", "monaghan_cleary", 0.04, 0.04),
        ("wcsph", "takeda", 0.075, 0.075),
    ] {
        let dir = tempfile::tempdir().unwrap();
        run_case(
            2,
            "lamb_oseen_vortex.toml",
            dir.path(),
            &[
                &format!("scheme={scheme}"),
                &format!("sph.viscosity={model}"),
                "flow.kind=batchelor",
                "domain.rings=63",
                "time.end=2",
                "output.interval=1",
            ],
        );
        let nu = summary(dir.path())["nu"].as_f64().unwrap();
        let peak = *diagnostics(dir.path(), "max_axial_velocity")
            .last()
            .unwrap();
        let exact_peak = exact_axial(w, nu, 0.0, t);
        let peak_error = (peak - exact_peak).abs() / exact_peak;
        let profile_error = last_axial_field(dir.path())
            .iter()
            .map(|(x, vz)| (vz - exact_axial(w, nu, (x[0] * x[0] + x[1] * x[1]).sqrt(), t)).abs())
            .fold(0.0, f64::max)
            / exact_peak;
        eprintln!("{scheme} {model}: peak error {peak_error:.2e}, profile {profile_error:.2e}");
        assert!(
            peak_error < peak_bound,
            "{scheme} {model}: peak {peak} against {exact_peak}"
        );
        assert!(
            profile_error < profile_bound,
            "{scheme} {model}: profile error {profile_error} of the peak"
        );
    }
}

#[test]
fn axial_flow_leaves_the_in_plane_motion_unchanged_to_the_bit() {
    // Also with particle shifting, whose correction of w feeds nothing back.
    for (scheme, shifting) in [
        ("isph", "none"),
        ("wcsph", "none"),
        ("isph", "fickian"),
        ("wcsph", "fickian"),
    ] {
        let (plain, axial) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let base = [
            format!("scheme={scheme}"),
            format!("sph.shifting={shifting}"),
            "domain.rings=32".into(),
            "time.end=0.8".into(),
            "output.interval=0.4".into(),
        ];
        let base: Vec<&str> = base.iter().map(String::as_str).collect();
        run_case(1, "lamb_oseen_dipole.toml", plain.path(), &base);
        let with_axial = [&base[..], &["flow.kind=batchelor_dipole"]].concat();
        run_case(1, "lamb_oseen_dipole.toml", axial.path(), &with_axial);
        let points = |dir: &std::path::Path| read_dataset::<f64>(dir, "Points");
        assert_eq!(
            points(plain.path()),
            points(axial.path()),
            "{scheme}: positions"
        );
        let (_, v, p) = last_snapshot(plain.path());
        let (_, v_axial, p_axial) = last_snapshot(axial.path());
        let planar = |rows: &[[f64; 3]]| rows.iter().map(|r| [r[0], r[1]]).collect::<Vec<_>>();
        assert_eq!(planar(&v), planar(&v_axial), "{scheme}: in-plane velocity");
        assert_eq!(p, p_axial, "{scheme}: pressure");
        assert!(v.iter().all(|r| r[2] == 0.0));
        assert!(
            v_axial.iter().any(|r| r[2] > 0.5),
            "{scheme}: no axial flow"
        );
    }
}

#[test]
fn ranks_agree_on_the_axial_velocity() {
    let overrides = [
        "flow.kind=batchelor_dipole",
        "domain.rings=32",
        "time.end=0.8",
        "output.interval=0.4",
    ];
    // The velocity compared holds v_z as its third component.
    let (_, differences) = compare_rank_counts("lamb_oseen_dipole.toml", &overrides);
    for (dv, _) in differences {
        assert!(dv < 1e-8, "velocity differs by {dv:e} (relative)");
    }
    let (_, differences) = compare_rank_counts("lamb_oseen_dipole_wcsph.toml", &overrides);
    for (dv, _) in differences {
        assert!(dv < 1e-12, "WCSPH velocity differs by {dv:e} (relative)");
    }
}

#[test]
fn a_resumed_batchelor_run_repeats_the_uninterrupted_one() {
    let axial = ["flow.kind=batchelor_dipole"];
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 1, 48, 1.0, &axial);
    assert!(dv == 0.0 && dp == 0.0, "ISPH, 1 rank: {dv:e}, {dp:e}");
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole_wcsph.toml", 1, 32, 0.4, &axial);
    assert!(dv == 0.0 && dp == 0.0, "WCSPH, 1 rank: {dv:e}, {dp:e}");
}

#[test]
fn the_axial_flux_is_conserved_over_a_dipole_run() {
    // The Gaussian axial flow is e^{-300} at the wall of R = 20: nothing crosses it, and
    // the pair terms are antisymmetric for equal densities (ISPH) and for Morris's
    // (ρₐ + ρᵦ)/(ρₐρᵦ) in WCSPH, so only round-off changes Σ m w / ρ₀.
    for scheme in ["isph", "wcsph"] {
        let dir = tempfile::tempdir().unwrap();
        run_case(
            2,
            "lamb_oseen_dipole.toml",
            dir.path(),
            &[
                &format!("scheme={scheme}"),
                "flow.kind=batchelor_dipole",
                "domain.rings=40",
                "time.end=2",
            ],
        );
        let flux = diagnostics(dir.path(), "axial_flux");
        let (first, drift) = (
            flux[0],
            flux.iter().map(|f| (f - flux[0]).abs()).fold(0.0, f64::max),
        );
        // Two Gaussians of W = 1: 2π.
        assert!(
            (first - 2.0 * std::f64::consts::PI).abs() < 0.01,
            "{scheme}: {first}"
        );
        assert!(
            drift < 1e-10 * first,
            "{scheme}: the flux drifts by {drift:e}"
        );
    }
}
