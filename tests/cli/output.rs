//! Output files: snapshot times, the vorticity diagnostics written, the file series
//! ParaView opens.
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

/// `particles.hdf.series`, ParaView's file series of the snapshot files, lists every
/// snapshot with its exact time (those of the index), after a run and after a resume
/// that extends it, also when a kill had left it one snapshot behind the index.
#[test]
fn the_file_series_lists_every_snapshot_with_its_time_after_a_run_and_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, dir.path(), &[]));
    let times: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(times, [0.0, 0.4, 0.8]);
    assert_eq!(file_series(dir.path()), series_of(&times));
    // What a kill between the index's rename and the series' leaves (the series one
    // snapshot behind), and one inside the series' next write.
    let series = dir.path().join("particles.hdf.series");
    let behind = serde_json::json!({
        "file-series-version": "1.0",
        "files": series_of(&times[..2])
            .iter()
            .map(|(name, time)| serde_json::json!({ "name": name, "time": time }))
            .collect::<Vec<_>>(),
    });
    std::fs::write(&series, behind.to_string()).unwrap();
    std::fs::write(dir.path().join("particles.hdf.series.tmp"), b"{\"file-").unwrap();
    let resumed = ["--resume", "--set", "time.end=1.6"];
    assert_success(&small_dipole(2, dir.path(), &resumed));
    let times: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(times.len(), 5);
    assert!((times[4] - 1.6).abs() < 1e-12, "{times:?}");
    assert_eq!(file_series(dir.path()), series_of(&times));
    for (name, _) in file_series(dir.path()) {
        assert!(dir.path().join(&name).is_file(), "{name}");
    }
    assert!(!dir.path().join("particles.hdf.series.tmp").exists());
}

/// `program`'s path if it is on PATH.
fn on_path(program: &str) -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(program))
        .find(|candidate| candidate.is_file())
}

/// What the test below runs in `pvpython`: opens the file series the way ParaView's
/// File > Open does (the reader its extension selects) and prints, as JSON, the reader,
/// the time steps, and the particle count, ids and velocities of the last step (each
/// float as text).
const PVPYTHON_SCRIPT: &str = r#"
import json, sys
from paraview.simple import OpenDataFile, GetParaViewVersion
from paraview import servermanager
from vtkmodules.numpy_interface import dataset_adapter as dsa
reader = OpenDataFile(sys.argv[1])
reader.UpdatePipelineInformation()
times = reader.TimestepValues
times = list(times) if hasattr(times, "__len__") else [times]
reader.UpdatePipeline(times[-1])
last = dsa.WrapDataObject(servermanager.Fetch(reader))
print(json.dumps({
    "paraview": str(GetParaViewVersion()),
    "reader": reader.GetXMLName(),
    # Each float as its shortest round-trip text, to be read back exactly.
    "times": [repr(float(t)) for t in times],
    "points": last.GetNumberOfPoints(),
    "id": last.PointData["id"].tolist(),
    "velocity": [repr(float(v)) for v in last.PointData["velocity"].ravel()],
}))
"#;

/// ParaView (`pvpython`, when it is on PATH; Debian 12's is 5.11, whose VTKHDF reader
/// knows no time steps and no `.vtkhdf` file name) opens `particles.hdf.series` as a time
/// series: one step per snapshot at the snapshots' times, and at the last one that
/// snapshot's particles, ids and velocities, exactly.
#[test]
fn paraview_opens_the_file_series_as_a_time_series() {
    let Some(pvpython) = on_path("pvpython") else {
        eprintln!(
            "pvpython is not on PATH: ParaView's reading of particles.hdf.series NOT tested \
             (scripts/setup installs it, Debian's python3-paraview)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, dir.path(), &[]));
    let script = dir.path().join("open_series.py");
    std::fs::write(&script, PVPYTHON_SCRIPT).unwrap();
    let output = std::process::Command::new("timeout")
        .arg("120")
        .arg(&pvpython)
        .arg(&script)
        .arg(dir.path().join("particles.hdf.series"))
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert!(
        output.status.success(),
        "pvpython failed:\n{stdout}\n{stderr}"
    );
    let line = stdout.lines().last().unwrap_or_default();
    let opened: serde_json::Value = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("{e}: pvpython printed\n{stdout}\n{stderr}"));
    eprintln!(
        "ParaView {} opened particles.hdf.series with {}: times {}, {} points at the last",
        opened["paraview"], opened["reader"], opened["times"], opened["points"]
    );
    let floats = |key: &str| -> Vec<f64> {
        let texts = opened[key].as_array().unwrap().iter();
        texts
            .map(|v| v.as_str().unwrap().parse().unwrap())
            .collect()
    };
    let times: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(floats("times"), times);
    let (ids, velocity, _) = last_snapshot(dir.path());
    assert_eq!(opened["points"], ids.len());
    let seen_ids: Vec<i64> = serde_json::from_value(opened["id"].clone()).unwrap();
    assert_eq!(seen_ids, ids);
    let velocity: Vec<f64> = velocity.into_iter().flatten().collect();
    assert!(
        floats("velocity") == velocity,
        "the last step is not the last snapshot"
    );
}
