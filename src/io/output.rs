//! The output files of a run on rank 0: creating them for a new run or reopening them to
//! resume, appending snapshots and diagnostics lines, and the blow-up file. Every call is
//! collective, so all ranks learn of a failed write.
use super::series::{write_atomically, SeriesError};
use super::{gather_snapshot, vtkhdf, DiagnosticsCsv, DiagnosticsRow, OutputPaths, SnapshotSeries};
use crate::parallel::comm;
use crate::physics::particles::Particles;
use anyhow::Context as _;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::path::PathBuf;

/// How [`OutputFiles`] opens its files: afresh for a new run (with the resolved case's text),
/// or to continue after a step of an earlier one.
enum Opening<'a> {
    New { case_toml: &'a str },
    ResumeAfter(usize),
}

/// Rank 0's output files; other ranks hold `None` and only take part in gathers.
pub struct OutputFiles {
    pub paths: OutputPaths,
    writer: Option<SnapshotSeries>,
    csv: Option<DiagnosticsCsv>,
    /// Time of the last snapshot in `particles.vtkhdf` (known on every rank).
    last_snapshot_time: Option<f64>,
}

impl OutputFiles {
    /// Creates the directory and files on rank 0, with `case.toml`, the resolved case as
    /// TOML (collective: every rank learns if it failed).
    pub fn create(
        comm: &SimpleCommunicator,
        paths: OutputPaths,
        case_toml: &str,
    ) -> anyhow::Result<OutputFiles> {
        Self::open(comm, paths, Opening::New { case_toml })
    }

    /// Reopens the files of a run to continue after `step`, whose state is the last
    /// snapshot, at `time` (collective).
    pub fn resume(
        comm: &SimpleCommunicator,
        paths: OutputPaths,
        step: usize,
        time: f64,
    ) -> anyhow::Result<OutputFiles> {
        let mut output = Self::open(comm, paths, Opening::ResumeAfter(step))?;
        output.last_snapshot_time = Some(time);
        Ok(output)
    }

    fn open(
        comm: &SimpleCommunicator,
        paths: OutputPaths,
        opening: Opening,
    ) -> anyhow::Result<OutputFiles> {
        let local = if comm.rank() == 0 {
            (|| -> anyhow::Result<_> {
                std::fs::create_dir_all(&paths.dir).with_context(|| {
                    format!("cannot create output directory {}", paths.dir.display())
                })?;
                let (csv, writer) = match opening {
                    Opening::New { case_toml } => {
                        std::fs::write(paths.case(), case_toml)
                            .with_context(|| format!("cannot write {}", paths.case().display()))?;
                        // A new run in an old directory: its blow-up is not this run's.
                        if paths.blowup().exists() {
                            std::fs::remove_file(paths.blowup()).with_context(|| {
                                format!("cannot remove {}", paths.blowup().display())
                            })?;
                        }
                        (
                            DiagnosticsCsv::create(&paths.diagnostics()),
                            SnapshotSeries::create(&paths.particles()),
                        )
                    }
                    Opening::ResumeAfter(step) => (
                        DiagnosticsCsv::resume(&paths.diagnostics(), step),
                        SnapshotSeries::open(&paths.particles()),
                    ),
                };
                let csv =
                    csv.with_context(|| format!("cannot write {}", paths.diagnostics().display()))?;
                let writer = writer?;
                Ok((Some(writer), Some(csv)))
            })()
        } else {
            Ok((None, None))
        };
        let (writer, csv) = comm::agree(comm, local)?;
        Ok(OutputFiles {
            paths,
            writer,
            csv,
            last_snapshot_time: None,
        })
    }

    /// Gathers and appends a snapshot (collective).
    pub fn snapshot<const D: usize>(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        time: f64,
    ) -> anyhow::Result<()> {
        let snapshot = gather_snapshot(comm, particles, time);
        let local = match (&mut self.writer, snapshot) {
            (Some(writer), Some(snapshot)) => writer.append(&snapshot).map_err(anyhow::Error::from),
            _ => Ok(()),
        };
        comm::agree(comm, local)?;
        self.last_snapshot_time = Some(time);
        Ok(())
    }

    /// [`OutputFiles::snapshot`] unless the last snapshot already holds the state at `time`
    /// (collective): a step that fails right after a snapshot adds no duplicate time.
    pub fn snapshot_if_new<const D: usize>(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        time: f64,
    ) -> anyhow::Result<()> {
        if self.last_snapshot_time == Some(time) {
            return Ok(());
        }
        self.snapshot(comm, particles, time)
    }

    /// Writes a blown-up state to its own file, `blowup.vtkhdf` (collective), so that the
    /// last snapshot of `particles.vtkhdf` stays the last finite state and `--resume`
    /// (with a smaller `time.dt`, say) can start from it.
    pub fn blowup_snapshot<const D: usize>(
        &self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        time: f64,
    ) -> anyhow::Result<PathBuf> {
        let path = self.paths.blowup();
        let snapshot = gather_snapshot(comm, particles, time);
        let local = match snapshot {
            Some(snapshot) => write_atomically(&path, |temporary| {
                vtkhdf::write_snapshot_file(temporary, &snapshot, &|_| {}).map_err(|cause| {
                    SeriesError::Hdf5 {
                        path: path.clone(),
                        cause,
                    }
                })
            })
            .map_err(anyhow::Error::from),
            None => Ok(()),
        };
        comm::agree(comm, local)?;
        Ok(path)
    }

    /// Appends a diagnostics line (rank 0).
    pub fn diagnostics(
        &mut self,
        comm: &SimpleCommunicator,
        row: &DiagnosticsRow,
    ) -> anyhow::Result<()> {
        let local = match &mut self.csv {
            Some(csv) => csv.write(row).context("cannot write diagnostics.csv"),
            None => Ok(()),
        };
        comm::agree(comm, local)
    }

    /// Time of the last snapshot written (or resumed from).
    pub fn last_snapshot_time(&self) -> Option<f64> {
        self.last_snapshot_time
    }

    pub fn snapshots(&self) -> usize {
        self.writer.as_ref().map_or(0, |w| w.snapshots())
    }
}
