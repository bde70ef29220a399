//! The time loop shared by both schemes, in named stages: [`TimeLoop::start`] (the
//! initial or resumed state, its measures and first output), then per step
//! [`TimeLoop::step`] (the boundary, the scheme's own step), [`TimeLoop::measure`] (the
//! blow-up checks, the lists for the new positions, the vorticity when due) and
//! [`TimeLoop::write`] (the diagnostics line, the snapshot when due), until the end or a
//! stop ([`TimeLoop::stop`]). A scheme is its [`Scheme::advance`]; a boundary its
//! [`Boundary::before_step`] and [`Boundary::after_step`]: the loop names neither.
use super::clock::Clock;
use super::diagnostics::{
    blow_up, exact_errors, flow_diagnostics, impossible_particle, EnergyBudget, EnergyGain,
    EnergyWatch, OWN_DISSIPATION_FACTOR,
};
use super::measure::{measure_vorticity, row, Budget, Measures, VorticityClock};
use super::progress::Progress;
use super::resume::ResumePoint;
use super::stop::StopRequest;
use super::summary::PhaseSeconds;
use crate::boundary::Boundary;
use crate::io::fault::Fault;
use crate::io::OutputFiles;
use crate::parallel::comm;
use crate::parallel::decomposition::Decomposition;
use crate::parallel::list_cache::{ListSeconds, ListSettings, NeighborListCache};
use crate::physics::flows::ExactFlow;
use crate::physics::kernel::Kernel;
use crate::physics::lattice::Lattice;
use crate::physics::particles::Particles;
use crate::schemes::stability::StabilityLimits;
use crate::schemes::{Scheme, StepReport, StepView};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::time::Instant;

/// Totals of a finished (or failed) run.
#[derive(Debug, Clone, Default)]
pub struct RunTotals {
    pub steps: usize,
    pub time: f64,
    pub seconds: PhaseSeconds,
    pub particles: usize,
    /// Rebuilds of the halo and neighbour lists.
    pub list_builds: usize,
    /// The first output time at which the kinetic energy stood above its lowest earlier
    /// value by more than [`crate::run::diagnostics::ENERGY_GAIN_TOLERANCE`].
    pub energy_gain: Option<EnergyGain>,
    /// The energy budget at the last vorticity measurement (the end, for a finished run).
    pub energy_budget: Option<EnergyBudget>,
    /// The first budget, at a snapshot, in which the scheme's own loss dominated
    /// ([`EnergyBudget::scheme_dominates`]).
    pub own_dissipation: Option<EnergyBudget>,
    /// The first time at which a step's viscous term added kinetic energy.
    pub viscous_gain_time: Option<f64>,
}

/// How a run that did not fail ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// At the case's end time (or step limit).
    Finished,
    /// Early, on request ([`StopRequest`]), after writing a snapshot to resume from.
    Stopped,
}

/// What the loop reads of the case.
pub struct LoopSettings<'a, const D: usize> {
    pub comm: &'a SimpleCommunicator,
    pub kernel: Kernel<D>,
    pub limits: StabilityLimits,
    /// `time.end`, `output.interval`, `time.max_steps`.
    pub end: f64,
    pub output_interval: f64,
    pub max_steps: Option<usize>,
    /// `output.vorticity_interval`.
    pub vorticity_interval: f64,
    /// The radius of the disc the vorticity's circulation and centroid are taken over.
    pub vorticity_region: f64,
    /// ρ₀ (the axial flux is Σ m w/ρ₀).
    pub rest_density: f64,
    pub rebalance_interval: usize,
    /// The lattice of the case: where fluid particles may be.
    pub lattice: &'a dyn Lattice<D>,
    /// The flow's exact solution, for a flow with one: the error columns.
    pub exact: Option<&'a dyn ExactFlow>,
    /// Where the run resumes (`isph --resume`); `None` starts at t = 0.
    pub resumed_from: Option<ResumePoint>,
    /// Set by SIGUSR1: end after the current step, with a snapshot.
    pub stop: &'a StopRequest,
}

/// What the loop works on.
pub struct LoopParts<'a, 'p, const D: usize> {
    pub scheme: &'a mut (dyn Scheme<D> + 'p),
    pub boundary: &'a dyn Boundary<D>,
    pub particles: &'a mut Particles<D>,
    pub decomposition: &'a mut Decomposition<D>,
    pub output: &'a mut OutputFiles,
    pub progress: &'a mut Progress,
    pub totals: &'a mut RunTotals,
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

/// The state of the loop between steps.
pub struct TimeLoop<'s, 'a, 'p, const D: usize> {
    settings: &'s LoopSettings<'s, D>,
    parts: LoopParts<'a, 'p, D>,
    lists: NeighborListCache<D>,
    clock: Clock,
    run_clock: RunClock,
    vorticity_clock: VorticityClock,
    /// The last line's measures (its vmax sets the next step's Δt).
    measures: Measures,
    initial_energy: f64,
    /// The last step's largest acceleration (the next step's Δt criterion).
    max_acceleration: f64,
    energy_watch: EnergyWatch,
    fault: Option<Fault>,
}

/// One step's result for the stages after it.
struct Stepped {
    dt: f64,
    limit: String,
    report: StepReport,
    started: Instant,
    seconds_before: PhaseSeconds,
}

/// Runs the scheme from the initial (or resumed) particles to the end time, or until a
/// stop is requested (collective). On a failed step the state at the start of that step
/// is written before the error is returned; `parts.totals` holds what was done either
/// way.
pub fn run<const D: usize>(
    settings: &LoopSettings<D>,
    parts: LoopParts<'_, '_, D>,
) -> anyhow::Result<Outcome> {
    let mut time_loop = TimeLoop::start(settings, parts)?;
    while !time_loop.clock.finished() {
        let stepped = time_loop.step()?;
        let (snapshot_due, stopping) = time_loop.measure(&stepped)?;
        time_loop.write(&stepped, snapshot_due)?;
        if stopping {
            return time_loop.stop(snapshot_due);
        }
    }
    Ok(Outcome::Finished)
}

impl<'s, 'a, 'p, const D: usize> TimeLoop<'s, 'a, 'p, D> {
    /// Start: the lists of the first step, the scheme's start (not when resumed), the
    /// measures of the state and, for a new run, its diagnostics line and snapshot; for
    /// a resumed one, the clock and the scheme's memory of the last step.
    fn start(
        settings: &'s LoopSettings<'s, D>,
        parts: LoopParts<'a, 'p, D>,
    ) -> anyhow::Result<Self> {
        let comm = settings.comm;
        let resumed = settings.resumed_from;
        let scheme = &mut *parts.scheme;
        let mut lists = NeighborListCache::new(ListSettings {
            kernel: settings.kernel,
            skin: scheme.neighbor_skin(),
            pairs: scheme.neighbor_pairs(),
            order: scheme.particle_order(),
            lifetime: scheme.neighbor_list_lifetime(),
            rebalance_interval: settings.rebalance_interval,
        });
        let seconds = lists.prepare(
            comm,
            parts.decomposition,
            parts.particles,
            &mut |comm, particles| scheme.after_reorder(comm, particles),
        );
        add_list_seconds(&mut parts.totals.seconds, seconds);
        if resumed.is_none() {
            let prepared = lists.lists();
            let view = StepView {
                halo: &prepared.halo,
                neighbors: &prepared.neighbors,
                generation: prepared.generation,
            };
            scheme.start(comm, parts.particles, &view)?;
        }
        let flow = flow_diagnostics(comm, parts.particles);
        let vorticity = measure_vorticity(
            comm,
            &settings.kernel,
            parts.particles,
            &lists.lists().neighbors,
            settings.vorticity_region,
        );
        // The budget runs from the last measurement: this state's, or, resuming from a
        // snapshot written after a failed step or a blow-up (whose vorticity is that of an
        // earlier measurement), that line of diagnostics.csv.
        let now = resumed.map_or(0.0, |r| r.time);
        let (since, energy, enstrophy) = resumed
            .and_then(|r| r.last_vorticity_measurement)
            .filter(|(time, _, _)| *time < now)
            .unwrap_or((now, flow.kinetic_energy, vorticity.enstrophy));
        let nu = settings.limits.nu;
        let exact = settings
            .exact
            .map(|exact| exact_errors(comm, parts.particles, exact, now));
        let measures = Measures {
            flow,
            exact,
            vorticity: Some((
                vorticity,
                Budget {
                    dissipation: f64::NAN,
                    viscous_dissipation: 2.0 * nu * vorticity.enstrophy,
                },
            )),
        };
        parts.totals.particles = flow.particles;
        // The lowest energy so far (over the run's earlier parts too), for the
        // energy-gain check.
        let lowest = resumed
            .and_then(|r| r.lowest_kinetic_energy)
            .unwrap_or((now, flow.kinetic_energy));
        let mut time_loop = TimeLoop {
            settings,
            lists,
            clock: Clock::new(settings.end, settings.output_interval, settings.max_steps),
            run_clock: RunClock {
                started: Instant::now(),
                before: resumed.map_or(0.0, |r| r.elapsed_seconds),
            },
            vorticity_clock: VorticityClock::new(
                settings.vorticity_interval,
                (since, now),
                (energy, enstrophy),
                resumed.map_or(0.0, |r| r.viscous_loss),
            ),
            initial_energy: resumed.map_or(flow.kinetic_energy, |r| r.initial_kinetic_energy),
            measures,
            max_acceleration: 0.0,
            energy_watch: EnergyWatch::new(lowest),
            fault: Fault::from_environment(),
            parts,
        };
        match resumed {
            None => time_loop.write_start()?,
            Some(point) => time_loop.resume(point),
        }
        Ok(time_loop)
    }

    /// The initial state's diagnostics line and snapshot.
    fn write_start(&mut self) -> anyhow::Result<()> {
        let comm = self.settings.comm;
        let line = row(
            self.settings.rest_density,
            (0, 0.0, 0.0),
            &self.measures,
            &StepReport::default(),
            (0.0, 0.0),
            "-",
        );
        self.parts.output.diagnostics(comm, &line)?;
        self.parts.output.snapshot(comm, self.parts.particles, 0.0)
    }

    /// Continues from `point`: the clock, the scheme's memory of the last step and the
    /// next Δt's acceleration criterion (the fluid particles keep the last step's).
    fn resume(&mut self, point: ResumePoint) {
        self.clock.resume(point.time, point.step);
        (self.parts.totals.steps, self.parts.totals.time) = (point.step, point.time);
        if self.clock.finished() {
            log::info!(
                "the run is already at t = {} (step {}): nothing to do",
                point.time,
                point.step
            );
        }
        self.parts.scheme.resume(point.last_dt);
        let particles = &*self.parts.particles;
        let local = (0..particles.owned())
            .filter(|&a| !particles.boundary[a])
            .map(|a| particles.acceleration[a].norm())
            .fold(0.0, f64::max);
        self.max_acceleration = comm::max(self.settings.comm, local);
    }

    /// Step: Δt from the last measures, the boundary's state for the step, the scheme's
    /// step on the lists prepared for its start, the boundary's move. A failed step
    /// writes the state at its start and returns the error.
    fn step(&mut self) -> anyhow::Result<Stepped> {
        let comm = self.settings.comm;
        let started = Instant::now();
        let seconds_before = self.parts.totals.seconds.clone();
        let (stable_dt, limit) = self
            .settings
            .limits
            .dt(self.measures.flow.vmax, self.max_acceleration);
        let dt = self.clock.clip(stable_dt);
        let prepared = self.lists.lists();
        let view = StepView {
            halo: &prepared.halo,
            neighbors: &prepared.neighbors,
            generation: prepared.generation,
        };
        self.parts.boundary.before_step(comm, self.parts.particles);
        let scheme_started = Instant::now();
        let report = match self
            .parts
            .scheme
            .advance(comm, self.parts.particles, &view, dt)
        {
            Ok(report) => report,
            Err(error) => return Err(self.failed_step(error, dt)),
        };
        self.add_scheme_seconds(&report, scheme_started.elapsed().as_secs_f64());
        self.max_acceleration = report.max_acceleration;
        self.parts.totals.list_builds = self.lists.builds();
        self.parts.boundary.after_step(self.parts.particles, dt);
        Ok(Stepped {
            dt,
            limit: format!("{limit:?}").to_lowercase(),
            report,
            started,
            seconds_before,
        })
    }

    /// A step failed: the state at its start is written, and the error says which step.
    fn failed_step(&mut self, error: anyhow::Error, dt: f64) -> anyhow::Error {
        let comm = self.settings.comm;
        self.parts.particles.drop_ghosts();
        log::error!(
            "step {} at t = {:.6} failed; writing the state at its start",
            self.clock.step + 1,
            self.clock.time
        );
        if let Err(write) =
            self.parts
                .output
                .snapshot_if_new(comm, self.parts.particles, self.clock.time)
        {
            log::error!("the state at the start of the failed step is lost: {write:#}");
        }
        error.context(format!(
            "step {} (t = {:.6}, dt = {dt:.3e})",
            self.clock.step + 1,
            self.clock.time
        ))
    }

    /// The scheme's phases, and the rest of its step's `seconds`.
    fn add_scheme_seconds(&mut self, report: &StepReport, seconds: f64) {
        let totals = &mut self.parts.totals.seconds;
        totals.assembly += report.assembly_seconds;
        totals.preconditioner_setup += report.setup_seconds;
        totals.ksp_solve += report.solve_seconds;
        totals.viscous += report.viscous_seconds;
        totals.rest += seconds
            - report.assembly_seconds
            - report.setup_seconds
            - report.solve_seconds
            - report.viscous_seconds;
    }

    /// Measure: the clock, the flow's measures and the blow-up checks, the lists for the
    /// new positions (which the next step uses), and the vorticity when it is due, when a
    /// snapshot, a stop or the end is, and when the boundary needs it. Returns whether a
    /// snapshot is due and whether the run stops after this step.
    fn measure(&mut self, stepped: &Stepped) -> anyhow::Result<(bool, bool)> {
        let comm = self.settings.comm;
        let started = Instant::now();
        let snapshot_due = self.clock.advance(stepped.dt);
        Fault::strike(self.fault, comm.rank() as usize, self.clock.step);
        let flow = flow_diagnostics(comm, self.parts.particles);
        self.energy_watch
            .observe(self.clock.time, flow.kinetic_energy);
        self.check_blow_up(&flow, stepped.dt)?;
        self.parts.totals.seconds.output += started.elapsed().as_secs_f64();
        if snapshot_due {
            // A run resumed from this snapshot builds new lists: so does this one.
            self.lists.expire();
        }
        let scheme = &mut *self.parts.scheme;
        let seconds = self.lists.prepare(
            comm,
            self.parts.decomposition,
            self.parts.particles,
            &mut |comm, particles| scheme.after_reorder(comm, particles),
        );
        add_list_seconds(&mut self.parts.totals.seconds, seconds);
        // Asked before the line is written, so that the state a stop writes has its
        // vorticity measured.
        let stopping = !self.clock.finished() && self.settings.stop.agreed(comm);
        let started = Instant::now();
        let due = self.vorticity_clock.advance(self.clock.time, stepped.dt);
        let needed = due
            || snapshot_due
            || stopping
            || self.clock.finished()
            || self.parts.boundary.needs_vorticity();
        let vorticity = needed.then(|| {
            let vorticity = measure_vorticity(
                comm,
                &self.settings.kernel,
                self.parts.particles,
                &self.lists.lists().neighbors,
                self.settings.vorticity_region,
            );
            let budget = self.vorticity_clock.measured(
                self.clock.time,
                flow.kinetic_energy,
                vorticity.enstrophy,
                self.settings.limits.nu,
            );
            self.parts.totals.energy_budget = Some(EnergyBudget::new(
                self.clock.time,
                self.initial_energy,
                flow.kinetic_energy,
                self.vorticity_clock.viscous_loss(),
            ));
            (vorticity, budget)
        });
        self.parts.totals.seconds.vorticity += started.elapsed().as_secs_f64();
        let exact = self
            .settings
            .exact
            .map(|exact| exact_errors(comm, self.parts.particles, exact, self.clock.time));
        self.measures = Measures {
            flow,
            vorticity,
            exact,
        };
        Ok((snapshot_due, stopping))
    }

    /// A non-finite or runaway flow, or a particle where none can be: the state goes to
    /// the blow-up file and the run ends with the reason.
    fn check_blow_up(
        &mut self,
        flow: &super::diagnostics::FlowDiagnostics,
        dt: f64,
    ) -> anyhow::Result<()> {
        let comm = self.settings.comm;
        let impossible = impossible_particle(self.parts.particles, self.settings.lattice)
            .map_or(Ok(()), |message| Err(anyhow::anyhow!(message)));
        let reason = blow_up(flow, self.initial_energy).or_else(|| {
            comm::agree(comm, impossible)
                .err()
                .map(|e| format!("{e:#}"))
        });
        let Some(reason) = reason else {
            return Ok(());
        };
        // The particles' vorticity is that of its last measurement (the step's start
        // when measured every step).
        let written =
            match self
                .parts
                .output
                .blowup_snapshot(comm, self.parts.particles, self.clock.time)
            {
                Ok(file) => format!("the state is in {}", file.display()),
                Err(write) => format!("its state could not be written ({write:#})"),
            };
        anyhow::bail!(
            "the flow blew up at step {} (t = {:.6}, dt = {dt:.3e}): {reason}; {written}, \
             and --resume continues from the last snapshot (t = {})",
            self.clock.step,
            self.clock.time,
            self.parts.output.last_snapshot_time().unwrap_or(0.0),
        );
    }

    /// Write: the step's diagnostics line, the snapshot when due (with the energy-gain
    /// check), the totals and the progress bar.
    fn write(&mut self, stepped: &Stepped, snapshot_due: bool) -> anyhow::Result<()> {
        let comm = self.settings.comm;
        let started = Instant::now();
        let seconds = stepped.started.elapsed().as_secs_f64();
        let line = row(
            self.settings.rest_density,
            (self.clock.step, self.clock.time, stepped.dt),
            &self.measures,
            &stepped.report,
            (seconds, self.run_clock.elapsed()),
            &stepped.limit,
        );
        self.parts.output.diagnostics(comm, &line)?;
        self.watch_viscous_term(&stepped.report);
        if snapshot_due {
            self.parts
                .output
                .snapshot(comm, self.parts.particles, self.clock.time)?;
            self.watch_energy();
            self.watch_budget();
        }
        let totals = &mut *self.parts.totals;
        totals.seconds.output += started.elapsed().as_secs_f64();
        log::debug!(
            "step {} seconds: {}",
            self.clock.step,
            totals.seconds.since(&stepped.seconds_before)
        );
        totals.steps = self.clock.step;
        totals.time = self.clock.time;
        self.parts.progress.update(
            self.clock.time,
            self.clock.step,
            stepped.dt,
            stepped.report.solve.as_ref().map(|s| s.iterations),
        );
        Ok(())
    }

    /// At a snapshot: the first rise of the kinetic energy above its low is warned about
    /// once and kept for the summary.
    fn watch_energy(&mut self) {
        let energy = self.measures.flow.kinetic_energy;
        let Some(gain) = self.energy_watch.gain(self.clock.time, energy) else {
            return;
        };
        let totals = &mut *self.parts.totals;
        if totals.energy_gain.is_none() && self.settings.comm.rank() == 0 {
            log::warn!(
                "the kinetic energy rose by {:.3}% from its low at t = {} to t = {}, \
                 though an unforced viscous flow only loses it: numerical noise is \
                 feeding the flow (summary.json energy_gain)",
                100.0 * gain.relative_rise,
                gain.from_time,
                gain.to_time
            );
        }
        totals.energy_gain.get_or_insert(gain);
    }

    /// The first step whose viscous term added kinetic energy is warned about once and
    /// kept for the summary: a dissipative operator never does, whatever the velocities,
    /// so the discrete term has lost that property on this particle set.
    fn watch_viscous_term(&mut self, report: &StepReport) {
        let gained = report
            .stage_dissipation
            .is_some_and(|stages| stages.viscous < 0.0);
        let totals = &mut *self.parts.totals;
        if !gained || totals.viscous_gain_time.is_some() {
            return;
        }
        totals.viscous_gain_time = Some(self.clock.time);
        if self.settings.comm.rank() == 0 {
            log::warn!(
                "at t = {} the viscous term added kinetic energy: its discrete operator is \
                 no longer dissipative on these particles, and particle-scale noise grows \
                 under it (scripts/viscous_spectrum.py measures how fast; summary.json \
                 viscous_gain_time)",
                self.clock.time
            );
        }
    }

    /// At a snapshot: the first budget in which the scheme's own loss dominates the
    /// viscous one is warned about once and kept for the summary.
    fn watch_budget(&mut self) {
        let totals = &mut *self.parts.totals;
        let Some(budget) = totals.energy_budget.filter(EnergyBudget::scheme_dominates) else {
            return;
        };
        if totals.own_dissipation.is_none() && self.settings.comm.rank() == 0 {
            log::warn!(
                "by t = {} the scheme itself has removed {:.2}% of the initial kinetic \
                 energy, more than {OWN_DISSIPATION_FACTOR} times the {:.2}% viscosity \
                 took (2ν∫Z dt): the numerical dissipation, not the viscosity, sets the \
                 decay (summary.json own_dissipation; the stage columns of \
                 diagnostics.csv say which term)",
                budget.time,
                100.0 * budget.scheme,
                100.0 * budget.viscous
            );
        }
        totals.own_dissipation.get_or_insert(budget);
    }

    /// Stop: the state of this step is written (if the step's snapshot did not), to
    /// resume from.
    fn stop(self, snapshot_written: bool) -> anyhow::Result<Outcome> {
        if !snapshot_written {
            self.parts.output.snapshot(
                self.settings.comm,
                self.parts.particles,
                self.clock.time,
            )?;
        }
        Ok(Outcome::Stopped)
    }
}

fn add_list_seconds(totals: &mut PhaseSeconds, seconds: ListSeconds) {
    totals.decomposition += seconds.decomposition;
    totals.neighbors += seconds.neighbors;
}
