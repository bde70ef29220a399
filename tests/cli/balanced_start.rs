//! WCSPH's balanced start (`wcsph.start = "balanced"`): the pressure it gives an isolated
//! Lamb-Oseen vortex against the exact one, the density of that pressure, the start-up
//! wave it removes, rank agreement and resume.
use crate::common::*;
use crate::resume_and_stop::whole_and_resumed_runs;
use std::path::Path;

/// The vortex case's swirl q: v_θ = q (1 - e^{-r²})/r.
const SWIRL: f64 = 0.5;

/// The exact pressure of the Lamb-Oseen vortex less its value at infinity,
/// p(r) = -ρ ∫_r^∞ v_θ²/s ds (ρ = 1), tabulated on `step` and read by interpolation.
struct ExactPressure {
    step: f64,
    values: Vec<f64>,
}

impl ExactPressure {
    fn new() -> Self {
        // Beyond s = 40, v_θ = q/s to 1e-300: the tail is q²/(2s²).
        let (end, step) = (40.0, 1e-4);
        let n = (end / step) as usize;
        let integrand = |s: f64| {
            let v = if s < 1e-8 {
                SWIRL * s
            } else {
                SWIRL * (1.0 - (-s * s).exp()) / s
            };
            if s < 1e-8 {
                0.0
            } else {
                v * v / s
            }
        };
        let mut values = vec![0.0; n + 1];
        values[n] = -SWIRL * SWIRL / (2.0 * end * end);
        for k in (0..n).rev() {
            let (a, b) = (k as f64 * step, (k + 1) as f64 * step);
            values[k] = values[k + 1] - 0.5 * step * (integrand(a) + integrand(b));
        }
        ExactPressure { step, values }
    }

    fn at(&self, r: f64) -> f64 {
        let x = r / self.step;
        let k = (x as usize).min(self.values.len() - 2);
        let f = x - k as f64;
        self.values[k] * (1.0 - f) + self.values[k + 1] * f
    }
}

/// The first snapshot's fluid particles: (r, pressure, density, volume).
fn initial_fluid(dir: &Path) -> Vec<(f64, f64, f64, f64)> {
    let counts: Vec<i64> = read_dataset(dir, "NumberOfPoints");
    let points: Vec<f64> = read_dataset(dir, "Points");
    let pressure: Vec<f64> = read_dataset(dir, "PointData/pressure");
    let density: Vec<f64> = read_dataset(dir, "PointData/density");
    let mass: Vec<f64> = read_dataset(dir, "PointData/mass");
    let boundary: Vec<u8> = read_dataset(dir, "PointData/boundary");
    (0..counts[0] as usize)
        .filter(|&i| boundary[i] == 0)
        .map(|i| {
            let r = points[3 * i].hypot(points[3 * i + 1]);
            (r, pressure[i], density[i], mass[i] / density[i])
        })
        .collect()
}

/// vmax at t = 1 against t = 0, less one: the vortex at Re = 5000 barely decays.
fn vmax_change(dir: &Path) -> f64 {
    let vmax = diagnostics(dir, "vmax");
    vmax.last().unwrap() / vmax[0] - 1.0
}

#[test]
fn a_balanced_vortex_starts_with_its_exact_pressure_and_sheds_no_sound() {
    let runs: Vec<_> = ["balanced", "rest_density"]
        .iter()
        .map(|start| {
            let dir = tempfile::tempdir().unwrap();
            run_case(
                2,
                "lamb_oseen_vortex.toml",
                dir.path(),
                &[
                    "scheme=wcsph",
                    &format!("wcsph.start={start}"),
                    "flow.reynolds=5000",
                    "domain.rings=63",
                    "time.end=1",
                    "output.interval=0.5",
                ],
            );
            dir
        })
        .collect();
    let balanced = runs[0].path();
    let fluid = initial_fluid(balanced);
    // The pressure, against the exact one with the same volume-weighted mean (the start's
    // level). Measured at nr = 63: 3.9% of the core's depth, 1.0% at nr = 126 (second
    // order in Δp); bound 5%.
    let exact = ExactPressure::new();
    let volume: f64 = fluid.iter().map(|f| f.3).sum();
    let offset: f64 = fluid
        .iter()
        .map(|f| f.3 * (f.1 - exact.at(f.0)))
        .sum::<f64>()
        / volume;
    let error = fluid
        .iter()
        .map(|f| (f.1 - exact.at(f.0) - offset).abs())
        .fold(0.0, f64::max);
    let depth = -exact.at(0.0);
    eprintln!(
        "balanced pressure off by {:.2}% of the core's depth",
        100.0 * error / depth
    );
    assert!(
        error < 0.05 * depth,
        "pressure off by {error:.3e}, {:.1}% of the core's depth {depth:.4}",
        100.0 * error / depth
    );
    // The density is the Tait equation's for that pressure: ((ρ/ρ₀)^7 - 1)/p = 7/(ρ₀c²)
    // at every particle.
    let ratios: Vec<f64> = fluid
        .iter()
        .filter(|f| f.1.abs() > 1e-3)
        .map(|f| (f.2.powi(7) - 1.0) / f.1)
        .collect();
    let spread = ratios
        .iter()
        .map(|r| (r / ratios[0] - 1.0).abs())
        .fold(0.0, f64::max);
    assert!(spread < 1e-9, "density and pressure disagree by {spread:e}");
    // Without the start, the vortex first builds its pressure deficit with a sound wave
    // that takes 0.74% of vmax in one time unit; balanced it keeps vmax to 0.043%
    // (measured −4.26e-4; bound 5% above it).
    let (kept, lost) = (vmax_change(balanced), vmax_change(runs[1].path()));
    eprintln!("vmax change over t = 1: balanced {kept:+.3e}, from rest density {lost:+.3e}");
    assert!(
        kept.abs() < 4.5e-4,
        "balanced vortex: vmax changed by {kept:e}"
    );
    assert!(
        lost < -0.004,
        "rest-density vortex: vmax changed by {lost:e}"
    );
    let report = &summary(balanced)["balanced_start"];
    assert!(
        report["ksp_iterations"][0].as_u64().unwrap() > 0,
        "{report}"
    );
    assert!(summary(runs[1].path()).get("balanced_start").is_none());
}

#[test]
fn a_balanced_dipole_agrees_on_one_two_and_three_ranks() {
    let overrides = [
        "wcsph.start=balanced",
        "domain.rings=32",
        "time.end=0.5",
        "output.interval=0.25",
    ];
    let (_dirs, differences) = compare_rank_counts("lamb_oseen_dipole_wcsph.toml", &overrides);
    for (dv, dp) in differences {
        // The start's two solves stop at the case's rtol (1e-13): ranks agree to that.
        assert!(
            dv < 1e-8 && dp < 1e-8,
            "relative differences {dv:e} (velocity), {dp:e} (pressure)"
        );
    }
}

#[test]
fn a_resumed_balanced_run_repeats_the_uninterrupted_one() {
    // A resumed run must not balance again: it continues from the snapshot.
    let (dv, dp) = whole_and_resumed_runs(
        "lamb_oseen_dipole_wcsph.toml",
        1,
        32,
        0.25,
        &["wcsph.start=balanced"],
    );
    assert!(
        dv == 0.0 && dp == 0.0,
        "resumed run differs: {dv:e}, {dp:e}"
    );
}
