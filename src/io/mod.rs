//! Output: the VTKHDF particle snapshots and their crash-safe series ([`vtkhdf`],
//! [`series`]), the per-step diagnostics CSV, the files of a run's directory
//! ([`OutputFiles`]), and faults on request for the tests of what a failure does
//! ([`fault`]).
//!
//! Snapshots are gathered to rank 0 (MPI_Gatherv) and written there with serial HDF5;
//! this keeps the files identical whatever the number of ranks (particles sorted by id).
//!
//! Imports [`crate::physics`] and [`crate::parallel`].
pub mod fault;
mod output;
pub mod series;
pub mod vtkhdf;

use crate::physics::particles::Particles;
use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;
pub use output::OutputFiles;
pub use series::SnapshotSeries;
use std::io::Write;
use std::path::{Path, PathBuf};
pub use vtkhdf::Snapshot;

/// Gathers the owned particles of all ranks onto rank 0, sorted by global id, with the
/// columns [`Particles::snapshot_columns`] lists and the owning rank (collective; `None`
/// on the other ranks).
pub fn gather_snapshot<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &Particles<D>,
    time: f64,
) -> Option<Snapshot> {
    let mut columns = particles.snapshot_columns();
    columns.push(vtkhdf::RANK_COLUMN);
    let words: usize = columns.iter().map(|c| c.components).sum();
    let id_at: usize = columns
        .iter()
        .take_while(|c| c.name != "id")
        .map(|c| c.components)
        .sum();
    let mut local = Vec::with_capacity(particles.owned() * words);
    for i in 0..particles.owned() {
        particles.pack_snapshot(i, &mut local);
        local.push(comm.rank() as f64);
    }
    let root = comm.process_at_rank(0);
    let count = local.len() as Count;
    if comm.rank() != 0 {
        root.gather_into(&count);
        root.gather_varcount_into(&local[..]);
        return None;
    }
    let mut counts = vec![0 as Count; comm.size() as usize];
    root.gather_into_root(&count, &mut counts[..]);
    let displs = crate::parallel::comm::displacements(&counts);
    let mut all = vec![0.0; counts.iter().map(|&c| c as usize).sum()];
    {
        let mut partition = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        root.gather_varcount_into_root(&local[..], &mut partition);
    }
    let mut records: Vec<&[f64]> = all.chunks_exact(words).collect();
    records.sort_unstable_by_key(|r| r[id_at] as u64);
    let mut snapshot = Snapshot {
        time,
        columns: columns
            .iter()
            .map(|&spec| (spec, Vec::with_capacity(records.len() * spec.components)))
            .collect(),
    };
    for record in records {
        let mut at = 0;
        for (spec, values) in &mut snapshot.columns {
            values.extend_from_slice(&record[at..at + spec.components]);
            at += spec.components;
        }
    }
    Some(snapshot)
}

/// One row of `diagnostics.csv`.
#[derive(Debug, Clone, Default)]
pub struct DiagnosticsRow {
    pub step: usize,
    pub time: f64,
    pub dt: f64,
    pub vmax: f64,
    pub y_v: f64,
    pub kinetic_energy: f64,
    /// Vorticity centroid and circulation of the half plane x > 0, enstrophy
    /// ([`crate::run::diagnostics::VorticityDiagnostics`]).
    pub x_c: f64,
    pub y_c: f64,
    pub circulation: f64,
    pub enstrophy: f64,
    /// -dE/dt measured since the last vorticity measurement (over the step when measured
    /// every step), and 2ν × the mean of the two enstrophies; NaN between measurements.
    pub dissipation: f64,
    pub viscous_dissipation: f64,
    /// What the step's viscous and pressure terms removed (per unit time; NaN on the
    /// initial line): [`crate::schemes::StageDissipation`].
    pub viscous_stage_dissipation: f64,
    pub pressure_stage_dissipation: f64,
    /// Largest |w| of the axial velocity, and the axial flux Σ mᵢwᵢ/ρ₀ (∫ w dA).
    pub max_axial_velocity: f64,
    pub axial_flux: f64,
    /// Largest particle shift of the step in units of h (`sph.shifting`).
    pub max_shift: f64,
    /// The velocity's L∞ and L1 errors against the exact solution and its kinetic
    /// energy ([`crate::run::diagnostics::ExactErrors`]; NaN for a flow without one).
    pub velocity_linf_error: f64,
    pub velocity_l1_error: f64,
    pub exact_kinetic_energy: f64,
    pub ksp_iterations: usize,
    pub ksp_residual: f64,
    /// ‖b - A p‖ / ‖b‖ of the solution, ‖A p‖ for b = 0
    /// ([`crate::petsc::SolveInfo::true_residual`]).
    pub true_residual: f64,
    pub ksp_reason: String,
    pub setup_seconds: f64,
    pub solve_seconds: f64,
    pub step_seconds: f64,
    pub dt_limit: String,
    /// Wall seconds since the run started, summed over its resumed parts.
    pub elapsed_seconds: f64,
}

/// `diagnostics.csv`, one line per step, flushed as written (rank 0).
pub struct DiagnosticsCsv {
    file: std::io::BufWriter<std::fs::File>,
}

impl DiagnosticsCsv {
    pub const HEADER: &'static str = "step,time,dt,vmax,y_v,kinetic_energy,x_c,y_c,circulation,enstrophy,dissipation,viscous_dissipation,viscous_stage_dissipation,pressure_stage_dissipation,max_axial_velocity,axial_flux,max_shift,velocity_linf_error,velocity_l1_error,exact_kinetic_energy,ksp_iterations,ksp_residual,true_residual,ksp_reason,setup_seconds,solve_seconds,step_seconds,dt_limit,elapsed_seconds";
    /// The layout before `true_residual` (2026-12-15), for the tests: a run written in an
    /// older layout is resumed with "nan" in the columns it lacks for its earlier steps.
    #[cfg(test)]
    const HEADER_WITHOUT_TRUE_RESIDUAL: &'static str = "step,time,dt,vmax,y_v,kinetic_energy,ksp_iterations,ksp_residual,ksp_reason,setup_seconds,solve_seconds,step_seconds,dt_limit,elapsed_seconds";

    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut file = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(file, "{}", Self::HEADER)?;
        file.flush()?;
        Ok(DiagnosticsCsv { file })
    }

    /// Reopens `path` to continue after step `last_step`: its later lines (steps done
    /// after the snapshot a run resumes from) are dropped first. The file is rewritten
    /// through a temporary copy, so a crash leaves either the old or the new file.
    /// Lines are kept up to the first one that is torn (fewer fields than the header)
    /// or beyond `last_step`.
    pub fn resume(path: &Path, last_step: usize) -> std::io::Result<Self> {
        let mut text = std::fs::read_to_string(path)?;
        if text.lines().next() != Some(Self::HEADER) {
            text = Self::in_current_layout(&text);
        }
        let fields = Self::HEADER.split(',').count();
        let kept: Vec<&str> = text
            .lines()
            .enumerate()
            .take_while(|(n, line)| {
                *n == 0
                    || line.split(',').count() == fields
                        && line
                            .split(',')
                            .next()
                            .and_then(|step| step.parse::<usize>().ok())
                            .is_some_and(|step| step <= last_step)
            })
            .map(|(_, line)| line)
            .collect();
        let temporary = path.with_extension("csv.tmp");
        std::fs::write(&temporary, kept.join("\n") + "\n")?;
        std::fs::rename(&temporary, path)?;
        let file = std::fs::OpenOptions::new().append(true).open(path)?;
        Ok(DiagnosticsCsv {
            file: std::io::BufWriter::new(file),
        })
    }

    /// `text` of an older layout in the current one, column by column by name: a column
    /// the old header lacks is "nan", one the current layout lacks is dropped. Torn lines
    /// (fewer fields than their header) stay torn, for [`DiagnosticsCsv::resume`] to cut.
    fn in_current_layout(text: &str) -> String {
        let mut lines = text.lines();
        let old: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        let columns: Vec<Option<usize>> = Self::HEADER
            .split(',')
            .map(|name| old.iter().position(|&o| o == name))
            .collect();
        let mut converted = vec![Self::HEADER.to_string()];
        for line in lines {
            let fields: Vec<&str> = line.split(',').collect();
            if fields.len() != old.len() {
                converted.push(String::new());
                continue;
            }
            let row: Vec<&str> = columns
                .iter()
                .map(|column| column.map_or("nan", |k| fields[k]))
                .collect();
            converted.push(row.join(","));
        }
        converted.join("\n") + "\n"
    }

    /// Time, Δt and vmax are written exactly (shortest round-trip form): a resumed run
    /// continues from them.
    pub fn write(&mut self, row: &DiagnosticsRow) -> std::io::Result<()> {
        writeln!(
            self.file,
            "{},{:e},{:e},{:e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.6e},{:.6e},{:.6e},{:.6e},{:.12e},{:.12e},{:.6e},{:.6e},{:.6e},{:.12e},{},{:.6e},{:.6e},{},{:.6e},{:.6e},{:.6e},{},{:.3}",
            row.step,
            row.time,
            row.dt,
            row.vmax,
            row.y_v,
            row.kinetic_energy,
            row.x_c,
            row.y_c,
            row.circulation,
            row.enstrophy,
            row.dissipation,
            row.viscous_dissipation,
            row.viscous_stage_dissipation,
            row.pressure_stage_dissipation,
            row.max_axial_velocity,
            row.axial_flux,
            row.max_shift,
            row.velocity_linf_error,
            row.velocity_l1_error,
            row.exact_kinetic_energy,
            row.ksp_iterations,
            row.ksp_residual,
            row.true_residual,
            row.ksp_reason,
            row.setup_seconds,
            row.solve_seconds,
            row.step_seconds,
            row.dt_limit,
            row.elapsed_seconds
        )?;
        self.file.flush()
    }
}

/// The files of one run's output directory.
#[derive(Debug, Clone)]
pub struct OutputPaths {
    pub dir: PathBuf,
}

impl OutputPaths {
    /// The index of the snapshots (one file each in [`OutputPaths::snapshots`]).
    pub fn particles(&self) -> PathBuf {
        self.dir.join("particles.vtkhdf")
    }
    /// The directory of the snapshot files.
    pub fn snapshots(&self) -> PathBuf {
        series::snapshot_directory(&self.particles())
    }
    pub fn diagnostics(&self) -> PathBuf {
        self.dir.join("diagnostics.csv")
    }
    /// The state of a run that blew up (one snapshot, non-finite values).
    pub fn blowup(&self) -> PathBuf {
        self.dir.join("blowup.vtkhdf")
    }
    pub fn summary(&self) -> PathBuf {
        self.dir.join("summary.json")
    }
    /// The resolved case the run started with (every key, overrides applied).
    pub fn case(&self) -> PathBuf {
        self.dir.join("case.toml")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_keeps_the_steps_of_a_file_written_in_an_older_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("diagnostics.csv");
        let old = [
            DiagnosticsCsv::HEADER_WITHOUT_TRUE_RESIDUAL,
            "0,0e0,0e0,1e0,0,0,0,0.000000e0,-,0,0,0,-,0.000",
            "1,1e-2,1e-2,1e0,0,0,12,1.0e-13,CONVERGED_RTOL,0.1,0.2,0.3,viscous,0.300",
            "2,2e-2,1e-2,1e0,0,0,11,1.0e-13,CONVERGED_RTOL,0.1,0.2,0.3,viscous,0.600",
        ];
        std::fs::write(&path, old.join("\n") + "\n").unwrap();
        let mut csv = DiagnosticsCsv::resume(&path, 1).unwrap();
        csv.write(&DiagnosticsRow {
            step: 2,
            true_residual: 5e-14,
            ..Default::default()
        })
        .unwrap();
        drop(csv);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        assert_eq!(lines[0], DiagnosticsCsv::HEADER);
        let fields = DiagnosticsCsv::HEADER.split(',').count();
        let column = DiagnosticsCsv::HEADER
            .split(',')
            .position(|name| name == "true_residual")
            .unwrap();
        for line in &lines[1..] {
            assert_eq!(line.split(',').count(), fields, "{line}");
        }
        let true_residuals: Vec<&str> = lines[1..]
            .iter()
            .map(|line| line.split(',').nth(column).unwrap())
            .collect();
        assert_eq!(true_residuals, ["nan", "nan", "5.000000e-14"]);
        assert!(lines[2].starts_with(
            "1,1e-2,1e-2,1e0,0,0,nan,nan,nan,nan,nan,nan,nan,nan,nan,nan,nan,nan,nan,nan,12,1.0e-13,nan,CONVERGED_RTOL,"
        ));
    }
}
