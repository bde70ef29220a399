//! The time loop shared by both schemes: neighbour lists, time step, the scheme's own
//! step, diagnostics, blow-up checks and output. A scheme is its
//! [`Scheme::advance`](crate::schemes::Scheme::advance).
use crate::case::Wall;
use crate::parallel::comm;
use crate::parallel::decomposition::Decomposition;
use crate::run::diagnostics::{
    blow_up, flow_diagnostics, impossible_particle, vorticity_diagnostics, EnergyGain, EnergyWatch,
    FlowDiagnostics, VorticityDiagnostics,
};
use crate::boundary::far_field::{self, VorticityMoments};
use crate::io::{DiagnosticsRow, OutputFiles, PhaseSeconds};
use crate::parallel::list_cache::{Lists, Neighborhood};
use crate::physics::operators;
use crate::physics::particles::Particles;
use crate::run::progress::Progress;
use crate::schemes::{Context, Scheme, StepReport, StepView};
use crate::run::clock::Clock;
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

/// What a diagnostics line says of the flow: the instant's measures and, when the
/// vorticity was measured at it, the vorticity's measures and the energy budget since the
/// last such line.
struct Measures {
    flow: FlowDiagnostics,
    vorticity: Option<(VorticityDiagnostics, Budget)>,
}

/// The energy budget between two vorticity measurements (one step apart when it is
/// measured every step).
#[derive(Debug, Clone, Copy)]
struct Budget {
    /// -dE/dt over the interval, measured: (E then - E now)/(t now - t then) (NaN at the
    /// start).
    dissipation: f64,
    /// What viscosity removes: 2ν × the interval's mean enstrophy (trapezoidal).
    viscous_dissipation: f64,
}

/// When the vorticity is measured (an SPH sum over the pairs, with the gradient
/// correction: for WCSPH it costs about half as much as the step itself): at every step
/// when `interval` is 0, else at the first step at or past each multiple of `interval`;
/// and always at a snapshot, a stop and the end. Between measurements the vorticity
/// columns of `diagnostics.csv` are `nan`.
struct VorticityClock {
    interval: f64,
    /// Time of the last measurement and the simulated time since (summed from the
    /// steps' Δt, so that measured every step the budget divides by the step's own Δt),
    /// and its energy and enstrophy.
    last_time: f64,
    span: f64,
    last_energy: f64,
    last_enstrophy: f64,
}

impl VorticityClock {
    /// The last measurement at `since` (of `energy` and `enstrophy`), the clock at `now`.
    fn new(interval: f64, (since, now): (f64, f64), energy: f64, enstrophy: f64) -> Self {
        Self {
            interval,
            last_time: since,
            span: now - since,
            last_energy: energy,
            last_enstrophy: enstrophy,
        }
    }

    /// Whether a measurement falls due at `time`, a step of `dt` after the last one.
    fn advance(&mut self, time: f64, dt: f64) -> bool {
        self.span += dt;
        // A relative slack so that a step landing on a multiple to rounding counts.
        let slot = |t: f64| (t / self.interval * (1.0 + 1e-12) + 1e-9).floor();
        // (An interval so small that t / interval overflows means every step.)
        self.interval == 0.0 || !slot(time).is_finite() || slot(time) > slot(self.last_time)
    }

    /// The budget since the last measurement, which `time`'s becomes.
    fn measured(&mut self, time: f64, energy: f64, enstrophy: f64, nu: f64) -> Budget {
        let budget = Budget {
            dissipation: (self.last_energy - energy) / self.span,
            viscous_dissipation: nu * (self.last_enstrophy + enstrophy),
        };
        *self = Self::new(self.interval, (time, time), energy, enstrophy);
        budget
    }
}

/// The vorticity columns of a line between measurements.
const UNMEASURED: (VorticityDiagnostics, Budget) = (
    VorticityDiagnostics {
        circulation: f64::NAN,
        x_c: f64::NAN,
        y_c: f64::NAN,
        enstrophy: f64::NAN,
    },
    Budget {
        dissipation: f64::NAN,
        viscous_dissipation: f64::NAN,
    },
);

fn row(
    rest_density: f64,
    (step, time, dt): (usize, f64, f64),
    measures: &Measures,
    report: &StepReport,
    (seconds, elapsed_seconds): (f64, f64),
    limit: &str,
) -> DiagnosticsRow {
    let solve = report.solve.as_ref();
    let flow = &measures.flow;
    let (vorticity, budget) = measures.vorticity.as_ref().unwrap_or(&UNMEASURED);
    DiagnosticsRow {
        step,
        time,
        dt,
        vmax: flow.vmax,
        y_v: flow.y_v,
        kinetic_energy: flow.kinetic_energy,
        x_c: vorticity.x_c,
        y_c: vorticity.y_c,
        circulation: vorticity.circulation,
        enstrophy: vorticity.enstrophy,
        dissipation: budget.dissipation,
        viscous_dissipation: budget.viscous_dissipation,
        viscous_stage_dissipation: report
            .stage_dissipation
            .map_or(f64::NAN, |stages| stages.viscous),
        projection_dissipation: report
            .stage_dissipation
            .map_or(f64::NAN, |stages| stages.projection),
        max_axial_velocity: flow.max_axial_velocity,
        axial_flux: flow.axial_momentum / rest_density,
        max_shift: report.max_shift,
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

/// The vorticity of the current velocities on the lists just prepared, into the
/// particles' `vorticity`, and its measures (collective).
fn measure_vorticity<const D: usize>(
    context: &Context<D>,
    particles: &mut Particles<D>,
    lists: &Lists,
) -> VorticityDiagnostics {
    let omega = operators::vorticity(particles, &lists.neighbors, &context.kernel);
    let owned = particles.owned();
    particles.vorticity[..owned].copy_from_slice(&omega[..owned]);
    vorticity_diagnostics(context.comm, particles, 0.5 * context.case.domain.radius)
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
///
/// Each step: the scheme's step on the lists prepared for its start; the blow-up check;
/// the lists for the new positions (which the next step uses, and on which the vorticity
/// of the new state is measured); the diagnostics line and, when due, the snapshot.
pub fn run<const D: usize>(
    context: &Context<D>,
    scheme: &mut dyn Scheme<D>,
    particles: &mut Particles<D>,
    decomposition: &mut Decomposition<D>,
    output: &mut OutputFiles,
    progress: &mut Progress,
    totals: &mut RunTotals,
) -> anyhow::Result<Outcome> {
    let comm = context.comm;
    let case = context.case;
    let nu = context.limits.nu;
    let mut clock = Clock::new(case.time.end, case.output.interval, case.time.max_steps);
    let run_clock = RunClock {
        started: Instant::now(),
        before: context.resumed_from.map_or(0.0, |r| r.elapsed_seconds),
    };
    let mut neighborhood = Neighborhood::new(
        scheme.neighbor_skin(),
        scheme.neighbor_pairs(),
        scheme.particle_order(),
        scheme.neighbor_list_lifetime(),
    );
    neighborhood.prepare(
        context,
        scheme,
        decomposition,
        particles,
        &mut totals.seconds,
    );
    if context.resumed_from.is_none() {
        let lists = neighborhood.lists();
        let view = StepView {
            halo: &lists.halo,
            neighbors: &lists.neighbors,
            generation: lists.generation,
        };
        scheme.start(context, particles, &view)?;
    }
    let flow = flow_diagnostics(comm, particles);
    let vorticity = measure_vorticity(context, particles, neighborhood.lists());
    let far_field = case.domain.wall == Wall::FarField;
    // The far field's sources: the fluid whose kernel support does not reach the wall.
    let far_field_sources = case.lattice().wall_radius() - context.kernel.support_radius();
    // The budget runs from the last measurement: this state's, or, resuming from a
    // snapshot written after a failed step or a blow-up (whose vorticity is that of an
    // earlier measurement), that line of diagnostics.csv.
    let now = context.resumed_from.map_or(0.0, |r| r.time);
    let (since, energy, enstrophy) = context
        .resumed_from
        .and_then(|r| r.last_vorticity_measurement)
        .filter(|(time, _, _)| *time < now)
        .unwrap_or((now, flow.kinetic_energy, vorticity.enstrophy));
    let mut vorticity_clock = VorticityClock::new(
        case.output.vorticity_interval,
        (since, now),
        energy,
        enstrophy,
    );
    let mut measures = Measures {
        flow,
        vorticity: Some((
            vorticity,
            Budget {
                dissipation: f64::NAN,
                viscous_dissipation: 2.0 * nu * vorticity.enstrophy,
            },
        )),
    };
    totals.particles = measures.flow.particles;
    let initial_energy = context
        .resumed_from
        .map_or(measures.flow.kinetic_energy, |r| r.initial_kinetic_energy);
    let mut max_acceleration = 0.0;
    // The lowest energy so far (over the run's earlier parts too), for the energy-gain
    // check.
    let mut energy_watch = EnergyWatch::new(
        context
            .resumed_from
            .and_then(|r| r.lowest_kinetic_energy)
            .unwrap_or((
                context.resumed_from.map_or(0.0, |r| r.time),
                measures.flow.kinetic_energy,
            )),
    );
    match &context.resumed_from {
        None => {
            let start = ((0, 0.0, 0.0), &StepReport::default());
            output.diagnostics(
                comm,
                &row(
                    case.flow.density,
                    start.0,
                    &measures,
                    start.1,
                    (0.0, 0.0),
                    "-",
                ),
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
    let fault = crate::io::fault::Fault::from_environment();
    while !clock.finished() {
        let step_started = Instant::now();
        let seconds_before = totals.seconds.clone();
        let (stable_dt, limit) = context.limits.dt(measures.flow.vmax, max_acceleration);
        let dt = clock.clip(stable_dt);
        let lists = neighborhood.lists();
        let view = StepView {
            halo: &lists.halo,
            neighbors: &lists.neighbors,
            generation: lists.generation,
        };
        if far_field {
            // This step's wall: the far field of the vorticity at its start. Imposed here,
            // not when that vorticity was measured, so that a run resumed from the
            // snapshot written then takes the same wall.
            let moments = VorticityMoments::of_fluid(comm, particles, far_field_sources);
            far_field::impose(particles, &moments);
        }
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
        totals.seconds.viscous += report.viscous_seconds;
        totals.seconds.rest += scheme_seconds
            - report.assembly_seconds
            - report.setup_seconds
            - report.solve_seconds
            - report.viscous_seconds;
        max_acceleration = report.max_acceleration;
        totals.list_builds = neighborhood.builds();
        if far_field {
            far_field::move_wall(particles, dt);
        }

        let started = Instant::now();
        let snapshot_due = clock.advance(dt);
        crate::io::fault::Fault::strike(fault, comm.rank() as usize, clock.step);
        let flow = flow_diagnostics(comm, particles);
        energy_watch.observe(clock.time, flow.kinetic_energy);
        let impossible = impossible_particle(particles, case.domain.radius)
            .map_or(Ok(()), |message| Err(anyhow::anyhow!(message)));
        let reason = blow_up(&flow, initial_energy).or_else(|| {
            comm::agree(comm, impossible)
                .err()
                .map(|e| format!("{e:#}"))
        });
        if let Some(reason) = reason {
            // The particles' vorticity is that of its last measurement (the step's start
            // when measured every step).
            let written = match output.blowup_snapshot(comm, particles, clock.time) {
                Ok(file) => format!("the state is in {}", file.display()),
                Err(write) => format!("its state could not be written ({write:#})"),
            };
            anyhow::bail!(
                "the flow blew up at step {} (t = {:.6}, dt = {dt:.3e}): {reason}; {written}, \
                 and --resume continues from the last snapshot (t = {})",
                clock.step,
                clock.time,
                output.last_snapshot_time().unwrap_or(0.0),
            );
        }
        totals.seconds.output += started.elapsed().as_secs_f64();
        if snapshot_due {
            // A run resumed from this snapshot builds new lists: so does this one.
            neighborhood.expire();
        }
        neighborhood.prepare(
            context,
            scheme,
            decomposition,
            particles,
            &mut totals.seconds,
        );
        // Asked before the line is written, so that the state a stop writes has its
        // vorticity measured.
        let stopping = !clock.finished() && context.stop.agreed(comm);
        let started = Instant::now();
        let vorticity_due = vorticity_clock.advance(clock.time, dt);
        // The far-field wall needs the vorticity at every step's start.
        let vorticity =
            (vorticity_due || snapshot_due || stopping || clock.finished() || far_field).then(
                || {
                    let vorticity = measure_vorticity(context, particles, neighborhood.lists());
                    let budget = vorticity_clock.measured(
                        clock.time,
                        flow.kinetic_energy,
                        vorticity.enstrophy,
                        nu,
                    );
                    (vorticity, budget)
                },
            );
        totals.seconds.vorticity += started.elapsed().as_secs_f64();
        let started = Instant::now();
        measures = Measures { flow, vorticity };
        let seconds = step_started.elapsed().as_secs_f64();
        output.diagnostics(
            comm,
            &row(
                case.flow.density,
                (clock.step, clock.time, dt),
                &measures,
                &report,
                (seconds, run_clock.elapsed()),
                &format!("{limit:?}").to_lowercase(),
            ),
        )?;
        if snapshot_due {
            output.snapshot(comm, particles, clock.time)?;
            if let Some(gain) = energy_watch.gain(clock.time, flow.kinetic_energy) {
                if totals.energy_gain.is_none() && comm.rank() == 0 {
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
        if stopping {
            if !snapshot_due {
                output.snapshot(comm, particles, clock.time)?;
            }
            return Ok(Outcome::Stopped);
        }
    }
    Ok(Outcome::Finished)
}
