//! Guards of the headline accuracy numbers of README.md ("How accurate") and
//! docs/validation.md. Each test runs the cheapest case that shows one of them (nr = 63,
//! the paper's disc of R = 20, to the headline's time) and fails if an error against an
//! answer independent of the program, the free-space reference solution in
//! `data/reference/` or an exact solution, is worse than the value measured when the
//! bound was set plus a stated margin. A change that makes a number better should lower
//! its bound to the new value plus the same margin.
//!
//! - **One rank and one thread** (`parallel.threads = 1`), so that a run gives the same
//!   numbers on every machine whatever its cores: the dipole on 2 ranks gave the same
//!   errors to four digits, so the margins are not for round-off.
//! - **One snapshot, at the end** (`output.interval` = the end time): a snapshot time cuts
//!   the step before it short, so the interval changes the step sequence and with it the
//!   errors (the isolated vortex's vmax error at nr = 63 is −3.18% with one snapshot and
//!   −2.74% with the case's one per time unit). Where docs/validation.md has the same
//!   numbers (the dipole's "At Re = 100" paragraph, the vortex's −3.18%, the first table
//!   of the Re = 5000 stages) its runs were these; the runs of its other tables write a
//!   snapshot every time unit, so their numbers differ from these by up to 0.4 points.
//! - **Times**: each test's doc gives its CPU seconds on one core of the 2-core VM.
//! - **Margins**: 5% of the measured error unless a test says otherwise. That is above
//!   what a change of the step sequence alone moved the dipole's errors (2-3%, one
//!   snapshot against fourteen) and below what the changes of docs/validation.md that
//!   make a result worse move them: h/dx = 1.8 against 1.33 at nr = 63 moves the
//!   dipole's x_c error by 18%, its largest vmax error by 26% and the vortex's by 65%;
//!   CFL 1/4 against 1/8 the vortex's by 156%. The isolated vortex's error at nr = 63 is the
//!   projection's splitting error, O(Δt), so a change of its steps moves it by more
//!   than 5% (the 14% above), and should: its bound holds for these steps.
use crate::common::*;
use std::path::Path;

/// Runs `case_file` with `overrides` on one rank and one thread into a fresh directory.
fn run(case_file: &str, overrides: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let overrides = [&["parallel.threads=1"][..], overrides].concat();
    run_case(1, case_file, dir.path(), &overrides);
    dir
}

/// Checks each (what, measured error, bound): |error| ≤ bound. Prints every value first,
/// so that a failure shows all of them.
fn assert_within(guards: &[(&str, f64, f64)]) {
    for (what, error, bound) in guards {
        eprintln!("{what}: {error:+.5} (bound ±{bound})");
    }
    let failed: Vec<String> = guards
        .iter()
        .filter(|(_, error, bound)| error.is_nan() || error.abs() > *bound)
        .map(|(what, error, bound)| format!("{what} {error:+.5} beyond ±{bound}"))
        .collect();
    assert!(failed.is_empty(), "worse than measured: {failed:?}");
}

/// Linear interpolation of `values(times)` at `t` (`times` increasing, `t` within them).
fn interpolate(times: &[f64], values: &[f64], t: f64) -> f64 {
    let k = times.partition_point(|&s| s <= t).clamp(1, times.len() - 1);
    let (t0, t1) = (times[k - 1], times[k]);
    let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    values[k - 1] + f * (values[k] - values[k - 1])
}

/// The columns `names` of `data/reference/lamb_oseen_dipole_re100_x0_2.csv` (the
/// dipole in the unbounded plane, a pseudo-spectral solution; its README in the same
/// folder).
fn reference(names: &[&str]) -> Vec<Vec<f64>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/reference/lamb_oseen_dipole_re100_x0_2.csv");
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|line| line.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    names
        .iter()
        .map(|name| {
            let k = header.iter().position(|h| h == name).unwrap();
            rows.iter().map(|row| row[k]).collect()
        })
        .collect()
}

/// A dipole run's errors against the reference, as `scripts/compare_reference.py`
/// takes them: the run's values interpolated linearly to the reference's times (every
/// 0.1).
struct DipoleErrors {
    /// The largest |vmax / ref − 1| over the reference's times up to the run's end, signed.
    largest_vmax: f64,
    /// Where it is.
    largest_at: f64,
    /// vmax / ref − 1 at t = 1.
    vmax_at_1: f64,
    /// y_c − ref and x_c − ref at the run's end.
    y_c: f64,
    x_c: f64,
}

fn dipole_errors(dir: &Path) -> DipoleErrors {
    let [t_ref, vmax_ref, x_ref, y_ref]: [Vec<f64>; 4] =
        reference(&["t", "vmax", "xc", "yc"]).try_into().unwrap();
    let (time, vmax) = (diagnostics(dir, "time"), diagnostics(dir, "vmax"));
    let end = *time.last().unwrap();
    let vmax_error = |k: usize| interpolate(&time, &vmax, t_ref[k]) / vmax_ref[k] - 1.0;
    let last = t_ref.iter().rposition(|&t| t <= end + 1e-9).unwrap();
    let largest = (0..=last)
        .max_by(|&a, &b| vmax_error(a).abs().total_cmp(&vmax_error(b).abs()))
        .unwrap();
    let at_1 = t_ref.iter().position(|t| (t - 1.0).abs() < 1e-9).unwrap();
    assert!((t_ref[last] - end).abs() < 1e-9, "the run ends at {end}");
    let last_of = |name| *diagnostics(dir, name).last().unwrap();
    DipoleErrors {
        largest_vmax: vmax_error(largest),
        largest_at: t_ref[largest],
        vmax_at_1: vmax_error(at_1),
        y_c: last_of("y_c") - y_ref[last],
        x_c: last_of("x_c") - x_ref[last],
    }
}

/// The largest swirl of a Lamb-Oseen vortex of swirl q (v_θ = q (1 − e^{−r²/σ²})/r,
/// σ² = 1 + 4νt, core radius 1 at t = 0): at r = σ√x, where e^x = 1 + 2x (Newton from
/// x = 1.3), vmax = q (1 − e^{−x}) / (σ √x) = 0.6382 q / σ.
fn lamb_oseen_vmax(q: f64, nu: f64, t: f64) -> f64 {
    let mut x = 1.3f64;
    for _ in 0..50 {
        x -= (x.exp() - 1.0 - 2.0 * x) / (x.exp() - 2.0);
    }
    q * (1.0 - (-x).exp()) / ((1.0 + 4.0 * nu * t).sqrt() * x.sqrt())
}

/// The vortex case's swirl and viscosity: q = 0.5, ν = Γ/Re = 2πq/100.
const SWIRL: f64 = 0.5;
const NU: f64 = 2.0 * std::f64::consts::PI * SWIRL / 100.0;

/// An isolated Lamb-Oseen vortex run's vmax / exact − 1: at the end, and the largest in
/// magnitude (signed) over the steps from t = 1 on, with its t. Before t = 1 the largest
/// is the lattice's sampling of the peak at t = 0 (−1.2% at nr = 63 in every run, the
/// fastest particle off the radius of the peak), not the decay.
fn vortex_errors(dir: &Path) -> (f64, f64, f64) {
    let (time, vmax) = (diagnostics(dir, "time"), diagnostics(dir, "vmax"));
    let errors: Vec<(f64, f64)> = time
        .iter()
        .zip(&vmax)
        .map(|(&t, &v)| (t, v / lamb_oseen_vmax(SWIRL, NU, t) - 1.0))
        .collect();
    let (at, largest) = errors
        .iter()
        .filter(|(t, _)| *t >= 1.0)
        .copied()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .unwrap();
    (errors.last().unwrap().1, largest, at)
}

#[test]
fn the_exact_lamb_oseen_peak_is_0_638_q() {
    // The constant the docs quote (vmax(t) = 0.638 q/√(1 + 4νt)), and the program's own.
    assert!((lamb_oseen_vmax(1.0, 0.0, 0.0) - 0.638).abs() < 5e-4);
    let ours = lamb_oseen_vmax(SWIRL, NU, 14.0);
    let program = isph::physics::flows::lamb_oseen_exact_vmax(SWIRL, NU, 14.0);
    assert!((ours / program - 1.0).abs() < 1e-12, "{ours} {program}");
}

/// **Guards the dipole against the reference in the paper's disc**: README's "How
/// accurate" row "the paper's disc R = 20" (nr = 126: largest |vmax error| 1.77%, y_c
/// +0.060, x_c +0.064 at t = 14) and docs/validation.md's "The dipole against the
/// reference" (its nr = 63 row: 3.96%, +0.090, +0.080), at the cheapest spacing of that
/// table: `cases/lamb_oseen_dipole.toml` (the paper's settings) at nr = 63 to t = 14, 113
/// steps, about 12 s. Measured (docs/validation.md's "At Re = 100" paragraph of the
/// corrected projection has the same run: 4.04% (11.7), +0.080, +0.091): largest vmax
/// error −4.038% (t = 11.7), y_c(14) − ref +0.0912, x_c(14) − ref +0.0803. Bounds: 5%
/// above each.
#[test]
fn the_dipole_at_nr63_keeps_its_errors_against_the_reference() {
    let dir = run(
        "lamb_oseen_dipole.toml",
        &["domain.rings=63", "output.interval=14"],
    );
    let errors = dipole_errors(dir.path());
    eprintln!("largest vmax error at t = {:.1}", errors.largest_at);
    assert_within(&[
        ("largest vmax error", errors.largest_vmax, 0.0424),
        ("y_c(14) - ref", errors.y_c, 0.0958),
        ("x_c(14) - ref", errors.x_c, 0.0843),
    ]);
}

/// **Guards the leapfrog's dipole**: README's row with `isph.time_integration =
/// "leapfrog"` (nr = 126: largest |vmax error| 1.57%, y_c +0.052, x_c +0.055; the
/// paper's step 1.77%, +0.060, +0.064), with `cases/lamb_oseen_dipole.toml` and the
/// leapfrog at nr = 63 to t = 14, 113 steps, about 15 s. Measured: largest vmax error
/// −3.097% (t = 11.8), y_c(14) − ref +0.0626, x_c(14) − ref +0.0629 (the paper's step:
/// −4.038%, +0.0912, +0.0803, the test above). Bounds: 5% above each.
#[test]
fn the_leapfrog_dipole_at_nr63_keeps_its_errors_against_the_reference() {
    let dir = run(
        "lamb_oseen_dipole.toml",
        &[
            "domain.rings=63",
            "output.interval=14",
            "isph.time_integration=leapfrog",
        ],
    );
    let errors = dipole_errors(dir.path());
    eprintln!(
        "largest vmax error {:.5} at t = {:.1}, y_c {:.4}, x_c {:.4}",
        errors.largest_vmax, errors.largest_at, errors.y_c, errors.x_c
    );
    assert_within(&[
        ("largest vmax error", errors.largest_vmax, 0.0325),
        ("y_c(14) - ref", errors.y_c, 0.0657),
        ("x_c(14) - ref", errors.x_c, 0.0660),
    ]);
}

/// **Guards the recommended WCSPH dipole**: README's row
/// `cases/lamb_oseen_dipole_wcsph_recommended.toml` (nr = 126, Morris: 1.78%) and
/// docs/validation.md's "WCSPH's recommended configuration" (the paper's WCSPH at the same
/// size 4.66%), with that case at nr = 63 to t = 14, about 1450 steps and 55 s.
/// Measured: largest vmax error −2.557% (t = 9.5), y_c(14) − ref +0.0732, x_c(14) − ref
/// +0.0481 (the paper's WCSPH at nr = 63: 7.97%). Bounds: 5% above each.
#[test]
fn the_recommended_wcsph_dipole_at_nr63_keeps_its_errors_against_the_reference() {
    let dir = run(
        "lamb_oseen_dipole_wcsph_recommended.toml",
        &["domain.rings=63", "output.interval=14"],
    );
    let errors = dipole_errors(dir.path());
    eprintln!("largest vmax error at t = {:.1}", errors.largest_at);
    assert_within(&[
        ("largest vmax error", errors.largest_vmax, 0.0268),
        ("y_c(14) - ref", errors.y_c, 0.0769),
        ("x_c(14) - ref", errors.x_c, 0.0505),
    ]);
}

/// **Guards the far-field wall**: README's row `cases/lamb_oseen_dipole_far_field.toml`
/// (nr = 126: 0.36%, −0.014, +0.063) and docs/validation.md's "The far-field wall" (no
/// image flow: vmax at t = 1 −0.08% off the reference against the resting wall's
/// −1.16%; the wall's share of y_c(14) 0.0028 against the resting wall's 0.077), with
/// that case at nr = 63 to t = 14, 114 steps, about 14 s. Measured: vmax error at t = 1
/// −0.1285% (the resting wall at the same spacing, the test above: −1.258%), largest
/// vmax error −2.615% (t = 11.8), y_c(14) − ref +0.0159 (resting +0.0912), x_c(14) −
/// ref +0.0794. Bounds: 5% above each; a wall that let its image flow back would fail
/// the first two by a point and y_c by 0.07.
#[test]
fn the_far_field_dipole_at_nr63_keeps_its_errors_against_the_reference() {
    let dir = run(
        "lamb_oseen_dipole_far_field.toml",
        &["domain.rings=63", "output.interval=14"],
    );
    let errors = dipole_errors(dir.path());
    eprintln!("largest vmax error at t = {:.1}", errors.largest_at);
    assert_within(&[
        ("vmax error at t = 1", errors.vmax_at_1, 0.00135),
        ("largest vmax error", errors.largest_vmax, 0.0275),
        ("y_c(14) - ref", errors.y_c, 0.0167),
        ("x_c(14) - ref", errors.x_c, 0.0834),
    ]);
}

/// **Guards the free-space dipole target**: docs/validation.md's "Targets" row
/// "free-space dipole, ISPH, Δp = 20/186: vmax within 0.3% for all t ≤ 14, |y_c − ref| ≤
/// 0.005 and |x_c − ref| ≤ 0.02 at t = 14" and README's last two "How accurate" rows
/// (R = 20, far-field wall, h/dx = 1.8, `sph.shifting = "fickian"`,
/// `isph.projection = "incremental_filtered"`: 0.32%, +0.003, +0.008 at nr = 186), at
/// that setting but nr = 63 to t = 14, 85 steps, about 24 s. Measured: largest vmax
/// error −1.954% (t = 11.0), y_c(14) − ref +0.0171, x_c(14) − ref +0.0487 (the far-field
/// run at h/dx = 1.33 without shifting, the test above: −2.615%, +0.0159, +0.0794).
/// Bounds: 5% above each.
#[test]
fn the_free_space_target_setting_at_nr63_keeps_its_errors_against_the_reference() {
    let dir = run(
        "lamb_oseen_dipole_far_field.toml",
        &[
            "domain.rings=63",
            "output.interval=14",
            "sph.h_over_dx=1.8",
            "sph.shifting=fickian",
            "isph.projection=incremental_filtered",
        ],
    );
    let errors = dipole_errors(dir.path());
    eprintln!("largest vmax error at t = {:.1}", errors.largest_at);
    assert_within(&[
        ("largest vmax error", errors.largest_vmax, 0.0206),
        ("y_c(14) - ref", errors.y_c, 0.0180),
        ("x_c(14) - ref", errors.x_c, 0.0512),
    ]);
}

/// **Guards the isolated Lamb-Oseen vortex at the paper's settings**: docs/validation.md's
/// "The isolated Lamb-Oseen vortex against its exact decay", its Morris, h/dx = 1.33,
/// nr = 63 row (−2.949% at t = 14 with the validation suite's snapshot every time unit;
/// −3.18% with one snapshot, as that section's "−3.18% and −0.97%" says), mostly the
/// projection's splitting error: `cases/lamb_oseen_vortex.toml` at nr = 63 to t = 14, 64
/// steps, about 7 s. Measured against the exact decay 0.638 q/√(1 + 4νt): −3.177% at
/// t = 14, largest −3.337% (t = 12.2). Bounds: 5% above each.
#[test]
fn the_isolated_vortex_at_the_papers_settings_keeps_its_decay_error() {
    let dir = run(
        "lamb_oseen_vortex.toml",
        &["domain.rings=63", "output.interval=14"],
    );
    let (end, largest, at) = vortex_errors(dir.path());
    eprintln!("largest vmax error at t = {at:.2}");
    assert_within(&[
        ("vmax error at t = 14", end, 0.0334),
        ("largest vmax error, t >= 1", largest, 0.0351),
    ]);
}

/// **Guards the isolated-vortex target**: docs/validation.md's "Targets" row "isolated
/// vortex, ISPH, nr = 186, h/dx = 1.8, each model: vmax error at t = 14 below 0.5%"
/// (met with the filtered increment: Morris −0.490%, Takeda −0.189% at CFL 1/8,
/// Monaghan-Cleary-Gingold −1.105%), at that setting (h/dx = 1.8,
/// `isph.projection = "incremental_filtered"`, CFL 1/8) but nr = 63, each model, 48-49
/// steps, about 8-11 s each. Measured against the exact decay, at t = 14 and the
/// largest from t = 1: Morris −1.729% and −1.912% (t = 13.0), Monaghan-Cleary-Gingold
/// −3.369% and −3.607% (t = 9.7), Takeda +0.609% and +1.090% (t = 10.8). Bounds: 5%
/// above each.
#[test]
fn the_isolated_vortex_at_the_targets_setting_keeps_each_models_decay_error() {
    for (model, end_bound, largest_bound) in [
        ("morris", 0.0182, 0.0201),
        ("monaghan_cleary", 0.0354, 0.0379),
        ("takeda", 0.0064, 0.0115),
    ] {
        let dir = run(
            "lamb_oseen_vortex.toml",
            &[
                "domain.rings=63",
                "output.interval=14",
                "sph.h_over_dx=1.8",
                "isph.projection=incremental_filtered",
                &format!("sph.viscosity={model}"),
            ],
        );
        let (end, largest, at) = vortex_errors(dir.path());
        eprintln!("{model}: largest vmax error at t = {at:.2}");
        assert_within(&[
            (
                format!("{model}: vmax error at t = 14").as_str(),
                end,
                end_bound,
            ),
            (
                format!("{model}: largest vmax error, t >= 1").as_str(),
                largest,
                largest_bound,
            ),
        ]);
    }
}

/// **Guards WCSPH's vortex decay**: docs/validation.md's "WCSPH, Morris" table of the
/// isolated vortex, its nr = 63, h/dx = 1.33 row (−0.122% at t = 14; "within 0.65% of
/// the exact rate", where ISPH at the same lattice is 3% off), with
/// `cases/lamb_oseen_vortex.toml --set scheme=wcsph` at nr = 63 to t = 14, 902 steps,
/// about 16 s. Measured against the exact decay: −0.122% at t = 14, largest +0.772%
/// (t = 9.1, the start-up's sound ringing in the core). Bounds: the largest 6% above;
/// the end value sits near a zero of that ringing (−0.04% at t = 12.8, −0.14% at 14),
/// where a shift of its phase that leaves the decay as it is moves it by a few
/// hundredths of a point, so its bound is 0.15% (margin 0.03 points).
#[test]
fn the_wcsph_vortex_keeps_its_decay_error() {
    let dir = run(
        "lamb_oseen_vortex.toml",
        &["scheme=wcsph", "domain.rings=63", "output.interval=14"],
    );
    let (end, largest, at) = vortex_errors(dir.path());
    eprintln!("largest vmax error at t = {at:.2}");
    assert_within(&[
        ("vmax error at t = 14", end, 0.0015),
        ("largest vmax error, t >= 1", largest, 0.0082),
    ]);
}

/// **Guards the isolated Batchelor vortex's axial peak**: docs/validation.md's "The
/// Batchelor vortex and dipole" table, its "ISPH, nr = 63" row (+3.92%, +3.89%, +6.13%
/// for Morris, Monaghan-Cleary-Gingold, Takeda at t = 2), against the exact peak
/// W/(1 + 4νt) of the axial velocity W e^{−r²/(1+4νt)}/(1 + 4νt), with
/// `cases/lamb_oseen_vortex.toml --set flow.kind=batchelor` at nr = 63 to t = 2, 1-2 s
/// each. Measured: +3.919%, +3.889%, +6.128%. Bounds: 5% above each.
/// (`axial::an_isolated_batchelor_vortex_keeps_the_exact_axial_decay_in_every_model_and_scheme`
/// checks the whole profile in both schemes on 2 ranks.)
#[test]
fn the_batchelor_vortex_keeps_its_axial_peak_error() {
    let (w, t) = (1.0, 2.0);
    let exact = w / (1.0 + 4.0 * NU * t);
    for (model, bound) in [
        ("morris", 0.0412),
        ("monaghan_cleary", 0.0409),
        ("takeda", 0.0644),
    ] {
        let dir = run(
            "lamb_oseen_vortex.toml",
            &[
                "flow.kind=batchelor",
                "domain.rings=63",
                "time.end=2",
                "output.interval=2",
                &format!("sph.viscosity={model}"),
            ],
        );
        let peak = *diagnostics(dir.path(), "max_axial_velocity")
            .last()
            .unwrap();
        assert_within(&[(
            format!("{model}: axial peak error").as_str(),
            peak / exact - 1.0,
            bound,
        )]);
    }
}

/// **Guards the Batchelor dipole at Re = 5000**: docs/validation.md's "The Batchelor
/// dipole at Re = 5000", the recommended ISPH configuration's own dissipation and axial
/// flux (`cases/batchelor_dipole_nr126.toml`: the leapfrog, shifting with A = 10,
/// BoomerAMG; at nr = 126 2.56% of the energy lost by t = 14 and the flux +0.13%), at
/// nr = 63 to t = 14, 133 steps, about 20 s. The exact answers: the flux Σ V v_z is
/// conserved, and viscosity takes at most 2ν Z(0) t = 2 (π/5000)(π/2) 14 = 0.028 of
/// E(0) = 2.06, 1.3% (Z = ½∫ω² dA = πq² per vortex at t = 0, and it only falls).
/// Measured: 4.151% lost, flux +1.884% (the first-order step with A = 2: 11.40%,
/// +15.8%). Bounds: 5% above each.
#[test]
fn the_re5000_batchelor_dipole_keeps_its_energy_loss_and_axial_flux() {
    let dir = run(
        "batchelor_dipole_nr126.toml",
        &["domain.rings=63", "output.interval=14"],
    );
    let (energy, flux) = (
        diagnostics(dir.path(), "kinetic_energy"),
        diagnostics(dir.path(), "axial_flux"),
    );
    let viscous_bound =
        2.0 * (std::f64::consts::PI / 5000.0) * (std::f64::consts::PI / 2.0) * 14.0 / energy[0];
    eprintln!("viscosity takes at most {viscous_bound:.4} of E(0)");
    assert_within(&[
        (
            "energy lost",
            1.0 - energy.last().unwrap() / energy[0],
            0.0436,
        ),
        (
            "axial flux change",
            flux.last().unwrap() / flux[0] - 1.0,
            0.0198,
        ),
    ]);
}
