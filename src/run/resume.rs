//! Resuming a run from the last snapshot in its output directory (`isph --resume`), so
//! that a run of hours loses at most one output interval to a crash, a time limit or a
//! kill, and can be extended to a later `time.end`.
//!
//! A snapshot holds every particle field a step reads (see [`crate::io::vtkhdf`]), in
//! f64. `diagnostics.csv` gives the rest, exactly (round-trip formatting): the step
//! number of the snapshot's time, that step's Δt (the WCSPH leapfrog's half kick needs
//! it), the initial vmax (WCSPH's sound speed is set from it) and the wall seconds spent
//! so far. Its lines after the snapshot are steps that will be done again: they are
//! dropped when the file is reopened (`DiagnosticsCsv::resume`).
use crate::case::Case;
use crate::io::series::last_snapshot_file;
use crate::io::vtkhdf::{read_last_snapshot, Snapshot};
use crate::io::OutputPaths;
use crate::physics::particles::{Particles, SchemeField};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

/// Where a resumed run starts (read here, used by the time loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumePoint {
    pub time: f64,
    pub step: usize,
    /// Δt of the step that reached `time` (0 at t = 0).
    pub last_dt: f64,
    /// vmax of the initial state (step 0).
    pub initial_vmax: f64,
    /// Kinetic energy of the initial state (0 if `diagnostics.csv` lacks it).
    pub initial_kinetic_energy: f64,
    /// (time, kinetic energy) of the step with the lowest energy up to `step`, for the
    /// energy-gain check (None if `diagnostics.csv` lacks the energy).
    pub lowest_kinetic_energy: Option<(f64, f64)>,
    /// (time, kinetic energy, enstrophy) of the last step up to `step` whose vorticity was
    /// measured (`output.vorticity_interval`), where the next budget starts (None if
    /// `diagnostics.csv` lacks the columns).
    pub last_vorticity_measurement: Option<(f64, f64, f64)>,
    /// 2ν∫Z dt up to that measurement, from the `viscous_dissipation` of the lines that
    /// close a budget interval (0 if `diagnostics.csv` lacks the columns).
    pub viscous_loss: f64,
    /// Wall seconds of the run up to `step`, over all its earlier parts.
    pub elapsed_seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    #[error("cannot resume: {0} does not exist (no earlier run in this output directory)")]
    Missing(PathBuf),
    #[error("cannot resume: cannot read {path}: {message}")]
    Unreadable { path: PathBuf, message: String },
    #[error("cannot resume: {0} holds no snapshot")]
    NoSnapshot(PathBuf),
    #[error(
        "cannot resume: the last snapshot has {found} particles but the case {expected} \
         (domain.* or the flow changed since the run started?)"
    )]
    ParticleCount { found: usize, expected: usize },
    #[error(
        "cannot resume: the last snapshot (t = {0}) holds non-finite values (the run blew \
         up; resuming would repeat it)"
    )]
    NonFinite(f64),
    #[error(
        "cannot resume: the case differs from the run's ({path}) in {keys} (only time.*, \
         the solvers' tables, isph.viscous_step, isph.projection, output.* and parallel.* \
         may change)"
    )]
    CaseChanged { path: PathBuf, keys: String },
    #[error("cannot resume: {path} has no step at the last snapshot's time t = {time}")]
    NoStep { path: PathBuf, time: f64 },
}

/// The state of the last snapshot and where it is in the run. Every rank reads the files
/// and keeps its share of the particles (ids ≡ rank mod ranks, as at the start; the first
/// rebalance then partitions them).
pub fn load<const D: usize>(
    paths: &OutputPaths,
    case: &Case,
    fields: &[SchemeField],
    expected_particles: usize,
    (rank, ranks): (usize, usize),
) -> Result<(Particles<D>, ResumePoint), ResumeError> {
    let file = paths.particles();
    if !file.exists() {
        return Err(ResumeError::Missing(file));
    }
    let unreadable = |path: &PathBuf, message: String| ResumeError::Unreadable {
        path: path.clone(),
        message,
    };
    let started_with = paths.case();
    if started_with.exists() {
        let text = std::fs::read_to_string(&started_with)
            .map_err(|e| unreadable(&started_with, e.to_string()))?;
        let keys = changed_keys(&text, case).map_err(|e| unreadable(&started_with, e))?;
        if !keys.is_empty() {
            return Err(ResumeError::CaseChanged {
                path: started_with,
                keys: keys.join(", "),
            });
        }
    } else {
        log::warn!(
            "{} is missing: cannot check that the case is the run's",
            started_with.display()
        );
    }
    let mut particles = Particles::<D>::with_fields(fields);
    // The last snapshot's own file, so that the state does not depend on how HDF5
    // resolves the index's links.
    let last = last_snapshot_file(&file)
        .map_err(|e| unreadable(&file, e.to_string()))?
        .ok_or_else(|| ResumeError::NoSnapshot(file.clone()))?;
    let snapshot = read_last_snapshot(&last, &particles.snapshot_columns())
        .map_err(|e| unreadable(&last, e.to_string()))?
        .ok_or_else(|| ResumeError::NoSnapshot(last.clone()))?;
    if snapshot.len() != expected_particles {
        return Err(ResumeError::ParticleCount {
            found: snapshot.len(),
            expected: expected_particles,
        });
    }
    let finite = snapshot
        .columns
        .iter()
        .all(|(_, values)| values.iter().all(|x| x.is_finite()));
    if !finite {
        return Err(ResumeError::NonFinite(snapshot.time));
    }
    let csv = paths.diagnostics();
    let text = std::fs::read_to_string(&csv).map_err(|e| unreadable(&csv, e.to_string()))?;
    let point = resume_point(&text, snapshot.time).ok_or(ResumeError::NoStep {
        path: csv,
        time: snapshot.time,
    })?;
    keep_particles_of_rank(&snapshot, &mut particles, rank, ranks);
    Ok((particles, point))
}

/// Case keys a resumed run may change: when and what it writes, how it steps and solves.
const MAY_CHANGE: [&str; 9] = [
    "name",
    "time.",
    "isph.pressure_solver.",
    "isph.viscous_solver.",
    "isph.viscous_step",
    "isph.projection",
    "wcsph.balanced_start_solver.",
    "output.",
    "parallel.",
];

/// Dotted keys whose values differ between the case a run started with (TOML text) and
/// `case`, leaving out those in [`MAY_CHANGE`].
fn changed_keys(started_with: &str, case: &Case) -> Result<Vec<String>, String> {
    fn flatten(prefix: &str, value: &toml::Value, out: &mut BTreeMap<String, String>) {
        match value {
            toml::Value::Table(table) => {
                for (key, value) in table {
                    flatten(&format!("{prefix}{key}."), value, out);
                }
            }
            other => {
                out.insert(prefix.trim_end_matches('.').to_string(), other.to_string());
            }
        }
    }
    // Through the schema first (with the keys of the previous release mapped), so that a
    // key added since (at its default) is no change.
    let before: toml::Value = match Case::of_run(started_with, std::path::Path::new("case.toml")) {
        Ok(case) => toml::Value::try_from(case).map_err(|e| e.to_string())?,
        Err(_) => toml::from_str(started_with).map_err(|e| e.to_string())?,
    };
    let now = toml::Value::try_from(case).map_err(|e| e.to_string())?;
    let (mut old, mut new) = (BTreeMap::new(), BTreeMap::new());
    flatten("", &before, &mut old);
    flatten("", &now, &mut new);
    let keys: BTreeSet<&String> = old.keys().chain(new.keys()).collect();
    Ok(keys
        .into_iter()
        .filter(|key| {
            !MAY_CHANGE
                .iter()
                .any(|free| *key == free || key.starts_with(free))
        })
        .filter(|key| old.get(*key) != new.get(*key))
        .cloned()
        .collect())
}

/// Field `k` of a `diagnostics.csv` line as a number (None if absent or not one).
fn number(row: &[&str], k: usize) -> Option<f64> {
    row.get(k).and_then(|v| v.parse::<f64>().ok())
}

/// Finds the step at `time` in the text of `diagnostics.csv` (the last such line).
fn resume_point(csv: &str, time: f64) -> Option<ResumePoint> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let column = |name: &str| header.iter().position(|&h| h == name);
    let (step, at, dt, vmax) = (
        column("step")?,
        column("time")?,
        column("dt")?,
        column("vmax")?,
    );
    let elapsed = column("elapsed_seconds");
    let energy = column("kinetic_energy");
    let enstrophy = column("enstrophy");
    // Lines cut short by a kill have fewer fields than the header: not steps.
    let rows: Vec<Vec<&str>> = lines
        .map(|line| line.split(',').collect::<Vec<_>>())
        .filter(|row| row.len() == header.len())
        .collect();
    let initial_vmax = number(rows.first()?, vmax)?;
    let initial_kinetic_energy = energy.and_then(|k| number(rows.first()?, k)).unwrap_or(0.0);
    let index = rows.iter().rposition(|row| {
        number(row, at).is_some_and(|t| (t - time).abs() <= 1e-12 * time.abs().max(1.0))
    })?;
    let row = &rows[index];
    let lowest_kinetic_energy = energy.and_then(|k| {
        rows[..=index]
            .iter()
            .filter_map(|row| Some((number(row, at)?, number(row, k)?)))
            .min_by(|x, y| x.1.total_cmp(&y.1))
    });
    let last_vorticity_measurement = energy.zip(enstrophy).and_then(|(e, z)| {
        rows[..=index].iter().rev().find_map(|row| {
            let measured = (number(row, at)?, number(row, e)?, number(row, z)?);
            (!measured.2.is_nan()).then_some(measured)
        })
    });
    let viscous_loss = viscous_loss(
        &rows[..=index],
        at,
        column("viscous_dissipation"),
        enstrophy,
    );
    Some(ResumePoint {
        time,
        step: row.get(step)?.parse().ok()?,
        last_dt: number(row, dt)?,
        initial_vmax,
        initial_kinetic_energy,
        lowest_kinetic_energy,
        last_vorticity_measurement,
        viscous_loss,
        elapsed_seconds: elapsed.and_then(|k| number(row, k)).unwrap_or(0.0),
    })
}

/// 2ν∫Z dt over `rows`: each line with a measured enstrophy after the first closes an
/// interval back to the one before, over which its `viscous_dissipation` is the mean.
fn viscous_loss(
    rows: &[Vec<&str>],
    time: usize,
    viscous: Option<usize>,
    enstrophy: Option<usize>,
) -> f64 {
    let (Some(viscous), Some(enstrophy)) = (viscous, enstrophy) else {
        return 0.0;
    };
    let measured: Vec<(f64, f64)> = rows
        .iter()
        .filter(|row| number(row, enstrophy).is_some_and(|z| !z.is_nan()))
        .filter_map(|row| Some((number(row, time)?, number(row, viscous)?)))
        .collect();
    measured
        .windows(2)
        .map(|pair| pair[1].1 * (pair[1].0 - pair[0].0))
        .sum()
}

/// Appends to `particles` those of the snapshot's that start on `rank`.
fn keep_particles_of_rank<const D: usize>(
    snapshot: &Snapshot,
    particles: &mut Particles<D>,
    rank: usize,
    ranks: usize,
) {
    let ids = snapshot.column("id").expect("id is a snapshot column");
    let mut words = Vec::new();
    for (k, &id) in ids.iter().enumerate() {
        if crate::parallel::decomposition::initial_rank(id as u64, ranks) != rank {
            continue;
        }
        words.clear();
        for (spec, values) in &snapshot.columns {
            words.extend_from_slice(&values[k * spec.components..(k + 1) * spec.components]);
        }
        particles.push_snapshot(&words);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_step_of_the_snapshot_time_is_found_exactly() {
        let csv = "step,time,dt,vmax,elapsed_seconds\n\
                   0,0e0,0e0,5e-1,0.000\n\
                   1,3.3e-2,3.3e-2,4.9e-1,1.500\n\
                   2,6.6e-2,3.3e-2,4.8e-1,3.000\n\
                   3,1e-1,3.0000000000000004e-1,4.7e-1,4.500\n\
                   4,1.33e-1,3.3e-2,4.6e-1,6.000\n\
                   5,1e-1\n";
        let point = resume_point(csv, 0.1).expect("found");
        assert_eq!(point.step, 3);
        assert_eq!(point.last_dt, 0.1 + 0.2);
        assert_eq!(point.initial_vmax, 0.5);
        assert_eq!(point.elapsed_seconds, 4.5);
        // No kinetic_energy column: 0, which turns the energy test for blow-ups off.
        assert_eq!(point.initial_kinetic_energy, 0.0);
        let with_energy = csv
            .replace("vmax,", "vmax,kinetic_energy,")
            .replace("0,0e0,0e0,5e-1,", "0,0e0,0e0,5e-1,2.5e0,")
            .replace(",4.7e-1,", ",4.7e-1,2.4e0,");
        let point = resume_point(&with_energy, 0.1).expect("found");
        assert_eq!((point.step, point.initial_kinetic_energy), (3, 2.5));
        assert_eq!(point.lowest_kinetic_energy, Some((0.1, 2.4)));
        assert_eq!(point.last_vorticity_measurement, None);
        // The vorticity measured at step 1, not at the resume point (step 3).
        let with_enstrophy = with_energy
            .replace("kinetic_energy,", "kinetic_energy,enstrophy,")
            .replace(",2.5e0,", ",2.5e0,1.5e0,")
            .replace(",4.9e-1,", ",4.9e-1,2.45e0,1.4e0,")
            .replace(",2.4e0,", ",2.4e0,NaN,")
            .replace(",4.8e-1,", ",4.8e-1,2.42e0,NaN,")
            .replace(",4.6e-1,", ",4.6e-1,2.3e0,1.3e0,");
        let point = resume_point(&with_enstrophy, 0.1).expect("found");
        assert_eq!(point.last_vorticity_measurement, Some((3.3e-2, 2.45, 1.4)));
        assert_eq!(resume_point(csv, 0.0).expect("start").step, 0);
        assert!(resume_point(csv, 0.2).is_none());
        assert_eq!(point.viscous_loss, 0.0);
    }

    #[test]
    fn the_viscous_loss_sums_the_measured_intervals_up_to_the_resume_point() {
        // Measured at t = 0, 0.1 and 0.3 (not at 0.2), resumed at 0.3; the line at 0.4
        // is after the snapshot. 2ν<Z> = 1 over [0, 0.1], 0.5 over [0.1, 0.3]: 0.2.
        let csv = "step,time,dt,vmax,enstrophy,viscous_dissipation\n\
                   0,0,0,1,3,0.3\n\
                   1,0.1,0.1,1,2,1\n\
                   2,0.2,0.1,1,NaN,NaN\n\
                   3,0.3,0.1,1,1,0.5\n\
                   4,0.4,0.1,1,1,7\n";
        let point = resume_point(csv, 0.3).expect("found");
        assert!(
            (point.viscous_loss - 0.2).abs() < 1e-15,
            "{}",
            point.viscous_loss
        );
    }

    #[test]
    fn only_physics_keys_must_stay_the_same() {
        let source = include_str!("../../cases/lamb_oseen_dipole.toml");
        let load = |overrides: &[&str]| {
            let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
            Case::from_toml(source, std::path::Path::new("case.toml"), &overrides).unwrap()
        };
        let started_with = toml::to_string(&load(&[])).unwrap();
        let later = load(&[
            "time.end=20",
            "isph.pressure_solver.pc=hypre",
            "output.interval=0.5",
        ]);
        assert!(changed_keys(&started_with, &later).unwrap().is_empty());
        let changed = load(&["sph.viscosity=takeda", "domain.rings=100"]);
        assert_eq!(
            changed_keys(&started_with, &changed).unwrap(),
            vec!["domain.rings", "sph.viscosity"]
        );
    }
}
