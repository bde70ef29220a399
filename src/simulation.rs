//! The time loop shared by both schemes: decomposition, neighbours, time step, the
//! scheme's own step, diagnostics and output. A scheme is its [`Scheme::advance`].
use crate::case::Case;
use crate::comm;
use crate::decomp::{Decomposition, Halo, ParticleOrder};
use crate::diagnostics::{blow_up, flow_diagnostics, FlowDiagnostics};
use crate::io::{
    gather_snapshot, DiagnosticsCsv, DiagnosticsRow, OutputPaths, PhaseSeconds, VtkHdfWriter,
};
use crate::kernel::GaussianKernel;
use crate::neighbors::{NeighborList, PairSet};
use crate::particles::Particles;
use crate::petsc::SolveInfo;
use crate::progress::Progress;
use crate::resume::ResumePoint;
use crate::stop::StopRequest;
use crate::timestep::{Clock, StabilityLimits};
use anyhow::Context as _;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::SVector;
use std::path::PathBuf;
use std::time::Instant;

/// What every part of a run reads and nobody changes.
pub struct Context<'a, const D: usize> {
    pub comm: &'a SimpleCommunicator,
    pub case: &'a Case,
    pub kernel: GaussianKernel<D>,
    pub limits: StabilityLimits,
    /// Where the run resumes (`isph --resume`); `None` starts at t = 0.
    pub resumed_from: Option<ResumePoint>,
    /// Set by SIGUSR1: end after the current step, with a snapshot.
    pub stop: &'a StopRequest,
}

/// This step's halo and neighbour lists, valid for the positions at the step's start.
pub struct StepView<'a> {
    pub halo: &'a Halo,
    pub neighbors: &'a NeighborList,
    /// Counts the rebuilds of the lists: while it stays the same, no particle migrated
    /// or was reordered, so particles keep their matrix rows.
    pub generation: usize,
}

/// What a scheme's step reports back.
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    pub solve: Option<SolveInfo>,
    pub assembly_seconds: f64,
    pub setup_seconds: f64,
    pub solve_seconds: f64,
    /// Nonzeros of the pressure matrix (ISPH).
    pub matrix_nonzeros: usize,
    /// Nonzeros of the matrix the preconditioner is built from (ISPH).
    pub preconditioner_nonzeros: usize,
    /// A new preconditioner was built this step (ISPH).
    pub preconditioner_built: bool,
    /// Largest particle acceleration over all ranks (for the next step's Δt).
    pub max_acceleration: f64,
}

/// One SPH formulation.
pub trait Scheme<const D: usize> {
    /// Advances the owned particles by `dt` (collective).
    fn advance(
        &mut self,
        context: &Context<D>,
        particles: &mut Particles<D>,
        view: &StepView,
        dt: f64,
    ) -> anyhow::Result<StepReport>;

    /// Extra search radius beyond 3h that lets neighbour lists and halos be reused over
    /// several steps (0: rebuild every step).
    fn neighbor_skin(&self) -> f64 {
        0.0
    }

    /// Steps a build of the neighbour lists may serve at most, even if no particle has
    /// moved beyond the skin (a scheme aligning other reuse, such as a preconditioner's,
    /// with the lists').
    fn neighbor_list_lifetime(&self) -> usize {
        usize::MAX
    }

    /// Restores what the scheme keeps between steps when a run resumes after a step of
    /// `last_dt` (the particle fields are restored by the caller).
    fn resume(&mut self, _last_dt: f64) {}

    /// Which pairs the neighbour lists hold: every pair from both ends, or each once.
    fn neighbor_pairs(&self) -> PairSet {
        PairSet::Both
    }

    /// How each rank orders its particles after a rebuild of the lists.
    fn particle_order(&self) -> ParticleOrder {
        ParticleOrder::Curve
    }

    /// The linear-solver preconditioner in use ("-" for explicit schemes).
    fn preconditioner(&self) -> String {
        "-".into()
    }
}

/// How [`Output`] opens its files: afresh for a new run (with the resolved case's text),
/// or to continue after a step of an earlier one.
enum Opening<'a> {
    New { case_toml: &'a str },
    ResumeAfter(usize),
}

/// Rank 0's output files; other ranks hold `None` and only take part in gathers.
pub struct Output {
    pub paths: OutputPaths,
    writer: Option<VtkHdfWriter>,
    csv: Option<DiagnosticsCsv>,
    /// Time of the last snapshot in `particles.vtkhdf` (known on every rank).
    last_snapshot_time: Option<f64>,
}

impl Output {
    /// Creates the directory and files on rank 0, with `case.toml`, the resolved case as
    /// TOML (collective: every rank learns if it failed).
    pub fn create(
        comm: &SimpleCommunicator,
        paths: OutputPaths,
        case_toml: &str,
    ) -> anyhow::Result<Output> {
        Self::open(comm, paths, Opening::New { case_toml })
    }

    /// Reopens the files of a run to continue after `step`, whose state is the last
    /// snapshot, at `time` (collective).
    pub fn resume(
        comm: &SimpleCommunicator,
        paths: OutputPaths,
        step: usize,
        time: f64,
    ) -> anyhow::Result<Output> {
        let mut output = Self::open(comm, paths, Opening::ResumeAfter(step))?;
        output.last_snapshot_time = Some(time);
        Ok(output)
    }

    fn open(
        comm: &SimpleCommunicator,
        paths: OutputPaths,
        opening: Opening,
    ) -> anyhow::Result<Output> {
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
                            VtkHdfWriter::create(&paths.particles()),
                        )
                    }
                    Opening::ResumeAfter(step) => (
                        DiagnosticsCsv::resume(&paths.diagnostics(), step),
                        VtkHdfWriter::open(&paths.particles()),
                    ),
                };
                let csv =
                    csv.with_context(|| format!("cannot write {}", paths.diagnostics().display()))?;
                let writer = writer
                    .with_context(|| format!("cannot write {}", paths.particles().display()))?;
                Ok((Some(writer), Some(csv)))
            })()
        } else {
            Ok((None, None))
        };
        let (writer, csv) = comm::agree(comm, local)?;
        Ok(Output {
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
            (Some(writer), Some(snapshot)) => {
                writer.append(&snapshot).context("cannot append snapshot")
            }
            _ => Ok(()),
        };
        comm::agree(comm, local)?;
        self.last_snapshot_time = Some(time);
        Ok(())
    }

    /// [`Output::snapshot`] unless the last snapshot already holds the state at `time`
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
            Some(snapshot) => VtkHdfWriter::create(&path)
                .and_then(|mut writer| writer.append(&snapshot))
                .with_context(|| format!("cannot write {}", path.display())),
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

    pub fn snapshots(&self) -> usize {
        self.writer.as_ref().map_or(0, |w| w.snapshots())
    }
}

/// The halo and neighbour lists of the current step.
pub struct Lists {
    pub halo: Halo,
    pub neighbors: NeighborList,
    /// Number of this build (see [`StepView::generation`]).
    pub generation: usize,
}

/// Keeps halo and neighbour lists across steps while no particle has moved more than half
/// the skin since they were built; rebuilds them (migration, curve order, matrix rows,
/// halo, lists) otherwise. With no skin they are rebuilt every step.
struct Neighborhood<const D: usize> {
    skin: f64,
    pairs: PairSet,
    order: ParticleOrder,
    /// Steps one build may serve at most, and the steps the current one has served.
    lifetime: usize,
    age: usize,
    lists: Option<Lists>,
    /// Owned positions when the lists were built.
    built_at: Vec<SVector<f64, D>>,
    builds: usize,
}

impl<const D: usize> Neighborhood<D> {
    fn new(skin: f64, pairs: PairSet, order: ParticleOrder, lifetime: usize) -> Self {
        Neighborhood {
            skin,
            pairs,
            order,
            lifetime,
            age: 0,
            lists: None,
            built_at: Vec::new(),
            builds: 0,
        }
    }

    /// Makes the next step build new lists, as a run resumed from the snapshot just
    /// written does: both then rebuild lists and preconditioner on the same steps, so on
    /// one rank a resumed run repeats the uninterrupted one bit for bit, with a skin and
    /// preconditioner reuse too. Costs at most one extra build per output interval.
    fn expire(&mut self) {
        self.age = self.lifetime;
    }

    /// Largest distance an owned particle of any rank moved since the last build (collective).
    fn moved(&self, comm: &SimpleCommunicator, particles: &Particles<D>) -> f64 {
        let local = self
            .built_at
            .iter()
            .zip(&particles.position)
            .map(|(old, new)| (new - old).norm())
            .fold(0.0, f64::max);
        comm::max(comm, local)
    }

    /// Lists valid for the particles' current positions (collective).
    fn prepare(
        &mut self,
        context: &Context<D>,
        decomposition: &mut Decomposition<D>,
        particles: &mut Particles<D>,
        seconds: &mut PhaseSeconds,
    ) -> &Lists {
        let comm = context.comm;
        let moved = if self.lists.is_some() && self.skin > 0.0 {
            self.moved(comm, particles)
        } else {
            f64::INFINITY
        };
        let reusable = 2.0 * moved < self.skin && self.age < self.lifetime;
        log::debug!(
            "neighbour lists: moved {moved:.3e}, skin {:.3e}, reuse {reusable}",
            self.skin
        );
        if reusable {
            self.age += 1;
            let lists = self.lists.as_mut().expect("checked");
            let started = Instant::now();
            lists.halo.update_vectors(comm, &mut particles.position);
            lists.halo.update_vectors(comm, &mut particles.velocity);
            lists.halo.update_scalars(comm, &mut particles.density);
            seconds.decomposition += started.elapsed().as_secs_f64();
            let started = Instant::now();
            lists
                .neighbors
                .refresh(&context.kernel, &particles.position);
            seconds.neighbors += started.elapsed().as_secs_f64();
            return lists;
        }
        let started = Instant::now();
        self.lists = None;
        particles.drop_ghosts();
        if self
            .builds
            .is_multiple_of(context.case.parallel.rebalance_interval)
        {
            decomposition.rebalance(comm, particles);
        }
        decomposition.migrate(comm, particles);
        decomposition.sort(particles, self.order);
        Decomposition::assign_rows(comm, particles);
        let halo = decomposition.exchange_halo(comm, particles);
        seconds.decomposition += started.elapsed().as_secs_f64();
        let started = Instant::now();
        let neighbors = NeighborList::build_with_skin(
            decomposition.grid(),
            &context.kernel,
            &particles.position,
            particles.owned(),
            self.skin,
            self.pairs,
        );
        seconds.neighbors += started.elapsed().as_secs_f64();
        self.built_at = particles.position[..particles.owned()].to_vec();
        self.builds += 1;
        self.age = 1;
        self.lists.insert(Lists {
            halo,
            neighbors,
            generation: self.builds,
        })
    }
}

/// Totals of a finished (or failed) run.
#[derive(Debug, Clone, Default)]
pub struct RunTotals {
    pub steps: usize,
    pub time: f64,
    pub seconds: PhaseSeconds,
    pub ksp_iterations: Vec<usize>,
    /// Largest ‖b - A p‖ / ‖b‖ of the pressure solves (ISPH).
    pub max_true_residual: f64,
    /// The norm the solver's tolerance was measured in (ISPH; None before a solve).
    pub residual_norm: Option<&'static str>,
    pub particles: usize,
    /// Nonzeros of the last pressure matrix (ISPH).
    pub matrix_nonzeros: usize,
    /// Nonzeros of the last matrix the preconditioner was built from (ISPH).
    pub preconditioner_nonzeros: usize,
    /// Preconditioners built (ISPH).
    pub preconditioner_setups: usize,
    /// Rebuilds of the halo and neighbour lists.
    pub list_builds: usize,
}

/// Wall-clock seconds of a run, counting those of the parts it resumed from.
struct RunClock {
    started: Instant,
    before: f64,
}

impl RunClock {
    fn elapsed(&self) -> f64 {
        self.before + self.started.elapsed().as_secs_f64()
    }
}

fn row(
    step: usize,
    time: f64,
    dt: f64,
    flow: &FlowDiagnostics,
    report: &StepReport,
    (seconds, elapsed_seconds): (f64, f64),
    limit: &str,
) -> DiagnosticsRow {
    let solve = report.solve.as_ref();
    DiagnosticsRow {
        step,
        time,
        dt,
        vmax: flow.vmax,
        y_v: flow.y_v,
        kinetic_energy: flow.kinetic_energy,
        ksp_iterations: solve.map_or(0, |s| s.iterations),
        ksp_residual: solve.map_or(0.0, |s| s.residual),
        true_residual: solve.map_or(0.0, |s| s.true_residual),
        ksp_reason: solve.map_or("-".to_string(), |s| s.reason_name.to_string()),
        setup_seconds: report.setup_seconds,
        solve_seconds: report.solve_seconds,
        step_seconds: seconds,
        dt_limit: limit.to_string(),
        elapsed_seconds,
    }
}

/// How a run that did not fail ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// At the case's end time (or step limit).
    Finished,
    /// Early, on request ([`StopRequest`]), after writing a snapshot to resume from.
    Stopped,
}

/// Runs `scheme` from the initial (or resumed, `context.resumed_from`) `particles` to the
/// case's end time, or until a stop is requested (collective). On a failed step the state
/// at the start of that step is written before the error is returned; `totals` holds
/// what was done either way.
pub fn run<const D: usize>(
    context: &Context<D>,
    scheme: &mut dyn Scheme<D>,
    particles: &mut Particles<D>,
    decomposition: &mut Decomposition<D>,
    output: &mut Output,
    progress: &mut Progress,
    totals: &mut RunTotals,
) -> anyhow::Result<Outcome> {
    let comm = context.comm;
    let case = context.case;
    let mut clock = Clock::new(case.time.end, case.output.interval, case.time.max_steps);
    let run_clock = RunClock {
        started: Instant::now(),
        before: context.resumed_from.map_or(0.0, |r| r.elapsed_seconds),
    };
    let mut flow = flow_diagnostics(comm, particles);
    totals.particles = flow.particles;
    let initial_energy = context
        .resumed_from
        .map_or(flow.kinetic_energy, |r| r.initial_kinetic_energy);
    let mut max_acceleration = 0.0;
    match &context.resumed_from {
        None => {
            output.diagnostics(
                comm,
                &row(0, 0.0, 0.0, &flow, &StepReport::default(), (0.0, 0.0), "-"),
            )?;
            output.snapshot(comm, particles, 0.0)?;
        }
        Some(point) => {
            clock.resume(point.time, point.step);
            (totals.steps, totals.time) = (point.step, point.time);
            if clock.finished() {
                log::info!(
                    "the run is already at t = {} (step {}): nothing to do",
                    point.time,
                    point.step
                );
            }
            scheme.resume(point.last_dt);
            // The next Δt's acceleration criterion: fluid particles keep the last step's.
            let local = (0..particles.owned())
                .filter(|&a| !particles.boundary[a])
                .map(|a| particles.acceleration[a].norm())
                .fold(0.0, f64::max);
            max_acceleration = comm::max(comm, local);
        }
    }
    let mut neighborhood = Neighborhood::new(
        scheme.neighbor_skin(),
        scheme.neighbor_pairs(),
        scheme.particle_order(),
        scheme.neighbor_list_lifetime(),
    );
    while !clock.finished() {
        let step_started = Instant::now();
        let seconds_before = totals.seconds.clone();
        let lists = neighborhood.prepare(context, decomposition, particles, &mut totals.seconds);
        let (stable_dt, limit) = context.limits.dt(flow.vmax, max_acceleration);
        let dt = clock.clip(stable_dt);
        let view = StepView {
            halo: &lists.halo,
            neighbors: &lists.neighbors,
            generation: lists.generation,
        };
        let started = Instant::now();
        let report = match scheme.advance(context, particles, &view, dt) {
            Ok(report) => report,
            Err(error) => {
                particles.drop_ghosts();
                log::error!(
                    "step {} at t = {:.6} failed; writing the state at its start",
                    clock.step + 1,
                    clock.time
                );
                if let Err(write) = output.snapshot_if_new(comm, particles, clock.time) {
                    log::error!("the state at the start of the failed step is lost: {write:#}");
                }
                return Err(error.context(format!(
                    "step {} (t = {:.6}, dt = {dt:.3e})",
                    clock.step + 1,
                    clock.time
                )));
            }
        };
        let scheme_seconds = started.elapsed().as_secs_f64();
        totals.seconds.assembly += report.assembly_seconds;
        totals.seconds.preconditioner_setup += report.setup_seconds;
        totals.seconds.ksp_solve += report.solve_seconds;
        totals.seconds.rest +=
            scheme_seconds - report.assembly_seconds - report.setup_seconds - report.solve_seconds;
        max_acceleration = report.max_acceleration;
        if let Some(solve) = &report.solve {
            totals.ksp_iterations.push(solve.iterations);
            totals.max_true_residual = totals.max_true_residual.max(solve.true_residual);
            totals.residual_norm = Some(solve.norm);
            totals.matrix_nonzeros = report.matrix_nonzeros;
            totals.preconditioner_nonzeros = report.preconditioner_nonzeros;
        }
        totals.preconditioner_setups += usize::from(report.preconditioner_built);
        totals.list_builds = neighborhood.builds;

        let started = Instant::now();
        let snapshot_due = clock.advance(dt);
        flow = flow_diagnostics(comm, particles);
        if let Some(reason) = blow_up(&flow, initial_energy) {
            let written = match output.blowup_snapshot(comm, particles, clock.time) {
                Ok(file) => format!("the state is in {}", file.display()),
                Err(write) => format!("its state could not be written ({write:#})"),
            };
            anyhow::bail!(
                "the flow blew up at step {} (t = {:.6}, dt = {dt:.3e}): {reason}; {written}, \
                 and --resume continues from the last snapshot (t = {})",
                clock.step,
                clock.time,
                output.last_snapshot_time.unwrap_or(0.0),
            );
        }
        let seconds = step_started.elapsed().as_secs_f64();
        output.diagnostics(
            comm,
            &row(
                clock.step,
                clock.time,
                dt,
                &flow,
                &report,
                (seconds, run_clock.elapsed()),
                &format!("{limit:?}").to_lowercase(),
            ),
        )?;
        if snapshot_due {
            output.snapshot(comm, particles, clock.time)?;
            neighborhood.expire();
        }
        totals.seconds.output += started.elapsed().as_secs_f64();
        log::debug!(
            "step {} seconds: {}",
            clock.step,
            totals.seconds.since(&seconds_before)
        );
        totals.steps = clock.step;
        totals.time = clock.time;
        progress.update(
            clock.time,
            clock.step,
            dt,
            report.solve.as_ref().map(|s| s.iterations),
        );
        if !clock.finished() && context.stop.agreed(comm) {
            if !snapshot_due {
                output.snapshot(comm, particles, clock.time)?;
            }
            return Ok(Outcome::Stopped);
        }
    }
    Ok(Outcome::Finished)
}
