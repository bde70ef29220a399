//! The time loop shared by both schemes: neighbour lists, time step, the scheme's own
//! step, diagnostics, blow-up checks and output. A scheme is its
//! [`Scheme::advance`](crate::scheme::Scheme::advance).
use crate::comm;
use crate::decomp::Decomposition;
use crate::diagnostics::{blow_up, flow_diagnostics, FlowDiagnostics};
use crate::io::{DiagnosticsRow, OutputFiles, PhaseSeconds};
use crate::neighborhood::Neighborhood;
use crate::particles::Particles;
use crate::progress::Progress;
use crate::scheme::{Context, Scheme, StepReport, StepView};
use crate::timestep::Clock;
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
    output: &mut OutputFiles,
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
        let lists = neighborhood.prepare(
            context,
            scheme,
            decomposition,
            particles,
            &mut totals.seconds,
        );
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
        totals.list_builds = neighborhood.builds();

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
                output.last_snapshot_time().unwrap_or(0.0),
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
