//! Output files: snapshot times.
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
