//! A run: [`run`], the library's entry point, and [`check`] (`isph --check`). A run is,
//! in order: what it is made of, from the case ([`setup`]); the time loop in named
//! stages ([`time_loop`]), with its measures ([`measure`], [`diagnostics`]), clock
//! ([`clock`]), progress ([`progress`]) and stop requests ([`stop`]); a resumed run's
//! state ([`resume`]); and `summary.json` ([`summary`]).
//!
//! ```no_run
//! use isph::case::Case;
//! use isph::run::{RunOptions, Start};
//! let universe = mpi::initialize().unwrap();
//! let world = universe.world();
//! let case = Case::load("cases/lamb_oseen_dipole.toml".as_ref(), &["domain.rings=30".into()])
//!     .unwrap()
//!     .case;
//! let summary = isph::run::run(&case, &RunOptions::new(&universe, &world, Start::Overwrite)).unwrap();
//! println!("{} steps to t = {}", summary.steps, summary.final_time);
//! ```
//!
//! Imports every layer below it.
pub mod clock;
pub mod diagnostics;
pub mod measure;
pub mod progress;
pub mod resume;
pub mod setup;
pub mod stop;
pub mod summary;
pub mod time_loop;

use crate::case::Case;
use crate::petsc::Petsc;
use crate::physics::flows::FlowKind;
use crate::schemes::isph::petsc_preconditioner;
use crate::schemes::Scheme;
use anyhow::Context as _;
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use progress::Progress;
use resume::ResumePoint;
use setup::Resolved;
use std::time::Instant;
pub use stop::StopRequest;
pub use summary::Summary as RunSummary;
use time_loop::{LoopParts, LoopSettings, Outcome, RunTotals};

/// How a run starts in its output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// A new run; refused if the directory holds one.
    New,
    /// A new run, replacing one the directory holds.
    Overwrite,
    /// Continuing the run the directory holds from its last snapshot (the same case; the
    /// end time may be later).
    Resume,
}

/// What a run takes besides its case: MPI, PETSc's command line, how it starts, and the
/// stop request a signal handler sets.
pub struct RunOptions<'a> {
    /// MPI, started by the caller.
    pub universe: &'a Universe,
    /// The ranks of the run.
    pub comm: &'a SimpleCommunicator,
    /// PETSc options (`-pressure_ksp_type cg`, ...), as after `--` on the command line.
    pub petsc_options: Vec<String>,
    pub start: Start,
    /// When set on any rank, the run ends after its current step with a snapshot.
    pub stop: StopRequest,
}

impl<'a> RunOptions<'a> {
    /// No PETSc options and a stop request nothing sets.
    pub fn new(universe: &'a Universe, comm: &'a SimpleCommunicator, start: Start) -> Self {
        RunOptions {
            universe,
            comm,
            petsc_options: Vec::new(),
            start,
            stop: StopRequest::default(),
        }
    }
}

/// Runs `case` (collective over `options.comm`): the initial or resumed state, the time
/// loop to the end time or a stop, `summary.json` however it ends. Returns the summary,
/// or the error that ended the run (after writing the summary with it).
pub fn run(case: &Case, options: &RunOptions) -> anyhow::Result<RunSummary> {
    case.check()?;
    match case.dimension {
        2 => run_in::<2>(case, options),
        3 => run_in::<3>(case, options),
        other => unreachable!("dimension {other} is refused by the case's check"),
    }
}

/// The resolved configuration of `case` for `options.comm`'s ranks, as `isph --check`
/// prints it: the particles, the time step, the solver or sound speed, and the case in
/// full (collective; nothing is written).
pub fn check(case: &Case, options: &RunOptions) -> anyhow::Result<String> {
    case.check()?;
    match case.dimension {
        2 => check_in::<2>(case, options),
        3 => check_in::<3>(case, options),
        other => unreachable!("dimension {other} is refused by the case's check"),
    }
}

fn run_in<const D: usize>(case: &Case, options: &RunOptions) -> anyhow::Result<RunSummary> {
    let started = Instant::now();
    let comm = options.comm;
    let (rank, ranks) = (comm.rank() as usize, comm.size() as usize);
    let threads = setup::threads_per_rank(case, comm);
    // Ignore "already built": a program may run several cases in one process.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global();
    let resolved = Resolved::of::<D>(case);
    let kernel = case.sph.kernel::<D>(resolved.spacing);
    let lattice = case.lattice::<D>();
    if options.start == Start::New {
        let paths = crate::io::OutputPaths {
            dir: case.output_dir(),
        };
        setup::refuse_to_replace(comm, &paths)?;
    }
    let (mut particles, resumed_from) = setup::initial_state::<D>(comm, case, options.start, 1)?;
    let initial_vmax = setup::initial_vmax(comm, case, &particles, resumed_from);
    let sound_speed = setup::sound_speed(case, initial_vmax)?;
    let limits = setup::stability_limits(case, &resolved, sound_speed, initial_vmax, rank);
    setup::warn_cautions(case, rank);

    let mut petsc_args = vec!["isph".to_string()];
    petsc_args.extend(options.petsc_options.iter().cloned());
    let petsc =
        Petsc::initialize(options.universe, &petsc_args).context("PETSc initialisation failed")?;
    setup::route_unprefixed_solver_options(&petsc, case, resumed_from.is_some(), rank)?;
    let physics = setup::scheme_physics(case, kernel, &resolved);
    let resumed = resumed_from.is_some();
    let mut scheme = setup::build_scheme(case, physics, &petsc, comm, sound_speed, resumed)?;
    let boundary = case.boundary::<D>(kernel.support_radius());
    let grid = crate::physics::neighbors::CellGrid::around(
        lattice.bounds(),
        &kernel,
        scheme.neighbor_skin(),
    );
    let mut decomposition = crate::parallel::decomposition::Decomposition::new(grid, comm)
        .with_periodic(boundary.periodic_box());
    let mut output = setup::open_output(comm, case, resumed_from)?;
    log::info!(
        "{}: {} particles on {ranks} rank(s) x {threads} thread(s), h = {:.5}, nu = {:.5e}, output {}",
        case.name, resolved.particles, resolved.h, resolved.nu, output.paths.dir.display()
    );
    let (lower, upper) = lattice.bounds();
    let exact = case.flow.exact(
        nalgebra::SVector::<f64, 2>::new(lower[0], lower[1]),
        upper[0] - lower[0],
        resolved.nu,
    );
    let settings = LoopSettings {
        comm,
        kernel,
        limits,
        end: case.time.end,
        output_interval: case.output.interval,
        max_steps: case.time.max_steps,
        vorticity_interval: case.output.vorticity_interval,
        vorticity_region: case.geometry().vorticity_region(),
        rest_density: case.flow.density,
        rebalance_interval: case.parallel.rebalance_interval,
        lattice: lattice.as_ref(),
        exact: exact
            .as_ref()
            .map(|exact| exact as &dyn crate::physics::flows::ExactFlow),
        resumed_from,
        stop: &options.stop,
    };
    let mut progress = Progress::new(
        rank == 0,
        resumed_from.map_or(0.0, |p| p.time),
        case.time.end,
    );
    let mut totals = RunTotals::default();
    let result = time_loop::run(
        &settings,
        LoopParts {
            scheme: scheme.as_mut(),
            boundary: boundary.as_ref(),
            particles: &mut particles,
            decomposition: &mut decomposition,
            output: &mut output,
            progress: &mut progress,
            totals: &mut totals,
        },
    );
    progress.finish();
    warn_unused_petsc_options(&petsc, rank);
    let ending = Ending {
        resolved: &resolved,
        threads,
        resumed_from,
        petsc_version: petsc.version().unwrap_or_default(),
        started,
    };
    let summary = summarize(
        case,
        comm,
        &ending,
        scheme.as_ref(),
        output.snapshots(),
        &totals,
        &result,
    );
    end_run(comm, summary, &output.paths, result, &scheme.closing_note())
}

/// `summary.json` however the run ended (collective), and the closing log line.
fn end_run(
    comm: &SimpleCommunicator,
    summary: RunSummary,
    paths: &crate::io::OutputPaths,
    result: anyhow::Result<Outcome>,
    closing_note: &str,
) -> anyhow::Result<RunSummary> {
    let written = if comm.rank() == 0 {
        summary
            .write(&paths.summary())
            .with_context(|| format!("cannot write {}", paths.summary().display()))
    } else {
        Ok(())
    };
    let written = crate::parallel::comm::agree(comm, written);
    let outcome = result?;
    written?;
    match outcome {
        Outcome::Stopped => log::info!(
            "stopped on request (SIGUSR1) at t = {} (step {}) after a snapshot; continue with --resume",
            summary.final_time,
            summary.steps
        ),
        Outcome::Finished => log::info!(
            "done: {} steps to t = {:.4} in {:.1} s{closing_note}; output in {}",
            summary.steps,
            summary.final_time,
            summary.wall_seconds,
            paths.dir.display()
        ),
    }
    Ok(summary)
}

fn check_in<const D: usize>(case: &Case, options: &RunOptions) -> anyhow::Result<String> {
    use std::fmt::Write as _;
    let comm = options.comm;
    let (rank, ranks) = (comm.rank() as usize, comm.size() as usize);
    let threads = setup::threads_per_rank(case, comm);
    let resolved = Resolved::of::<D>(case);
    let kernel = case.sph.kernel::<D>(resolved.spacing);
    let stride = setup::check_stride(resolved.particles);
    let (particles, _) = setup::initial_state::<D>(comm, case, Start::New, stride)?;
    let initial_vmax = setup::initial_vmax(comm, case, &particles, None);
    let sound_speed = setup::sound_speed(case, initial_vmax)?;
    let limits = setup::stability_limits(case, &resolved, sound_speed, initial_vmax, rank);
    setup::warn_cautions(case, rank);
    let (dt, limit) = limits.dt(initial_vmax, 0.0);
    let steps = (case.time.end / dt).ceil() as usize;
    let mut text = String::new();
    let _ = writeln!(
        text,
        "scheme = {}, flow = {}, viscosity = {:?}",
        case.scheme.name(),
        FlowKind::name(case.flow.kind),
        case.sph.viscosity
    );
    let _ = writeln!(
        text,
        "particles = {} ({} boundary, {}, spacing = {:.6}, h = {:.6} (h/dx = {}), kernel = {}, support = {:.6}",
        resolved.particles, resolved.boundary, case.geometry().describe(case.domain.wall),
        resolved.spacing, resolved.h, case.sph.h_over_dx, case.sph.kernel.name(), kernel.support_radius()
    );
    let sampled = if stride > 1 {
        format!(" (over 1 in {stride} lattice sites)")
    } else {
        String::new()
    };
    let _ = writeln!(
        text,
        "Re = {}, nu = {:.6e}, initial vmax = {:.6}{sampled}",
        case.flow.reynolds, resolved.nu, initial_vmax
    );
    let _ = writeln!(
        text,
        "estimated dt = {dt:.6e} ({limit:?}), steps to t = {} about {steps}",
        case.time.end
    );
    let _ = match sound_speed {
        Some(c) => writeln!(
            text,
            "sound speed = {c:.6}, initial Mach number = {:.4}, Tait gamma = 7",
            initial_vmax / c
        ),
        None => {
            let solver = &case.isph.pressure_solver;
            writeln!(
                text,
                "pressure solver (-pressure_*): ksp = {}, pc = {} (PETSc type {}), rtol = {:e}, reference = {:?}",
                solver.ksp,
                solver.pc.name(),
                petsc_preconditioner(solver.pc, ranks).0,
                solver.rtol,
                solver.pressure_reference
            )
        }
    };
    let _ = writeln!(
        text,
        "ranks = {ranks}, threads per rank = {threads}, output = {}",
        case.output_dir().display()
    );
    let _ = writeln!(text, "{}", toml::to_string(case).unwrap_or_default());
    Ok(text)
}

/// A misspelt or inapplicable PETSc option is silently ignored by PETSc: say so.
fn warn_unused_petsc_options(petsc: &Petsc, rank: usize) {
    if rank != 0 {
        return;
    }
    for option in petsc.unused_options().unwrap_or_default() {
        log::warn!(
            "PETSc option {option} was never used: misspelt, or not read by this run's solver"
        );
    }
}

/// What [`summarize`] needs beyond the run itself.
struct Ending<'a> {
    resolved: &'a Resolved,
    threads: usize,
    resumed_from: Option<ResumePoint>,
    petsc_version: String,
    started: Instant,
}

/// `summary.json` of the run, however it ended.
fn summarize<const D: usize>(
    case: &Case,
    comm: &SimpleCommunicator,
    ending: &Ending,
    scheme: &dyn Scheme<D>,
    snapshots: usize,
    totals: &RunTotals,
    result: &anyhow::Result<Outcome>,
) -> RunSummary {
    let resolved = ending.resolved;
    let resumed_from = ending.resumed_from;
    let wall_seconds = ending.started.elapsed().as_secs_f64();
    let steps_here = totals
        .steps
        .saturating_sub(resumed_from.map_or(0, |p| p.step));
    RunSummary {
        case: case.name.clone(),
        scheme: case.scheme.name().to_string(),
        viscosity: format!("{:?}", case.sph.viscosity),
        particles: resolved.particles,
        boundary_particles: resolved.boundary,
        ranks: comm.size() as usize,
        threads_per_rank: ending.threads,
        steps: totals.steps,
        final_time: totals.time,
        snapshots,
        wall_seconds,
        particle_steps_per_second: resolved.particles as f64 * steps_here as f64 / wall_seconds,
        resumed_from_time: resumed_from.map(|p| p.time),
        resumed_from_step: resumed_from.map(|p| p.step),
        run_wall_seconds: resumed_from.map_or(0.0, |p| p.elapsed_seconds) + wall_seconds,
        seconds: totals.seconds.clone(),
        scheme_summary: scheme.summary(),
        neighbor_list_builds: totals.list_builds,
        energy_gain: totals.energy_gain,
        energy_budget: totals.energy_budget,
        own_dissipation: totals.own_dissipation,
        viscous_gain_time: totals.viscous_gain_time,
        petsc_version: ending.petsc_version.clone(),
        h: resolved.h,
        spacing: resolved.spacing,
        nu: resolved.nu,
        completed: matches!(result, Ok(Outcome::Finished)),
        stopped_on_request: matches!(result, Ok(Outcome::Stopped)),
        error: result.as_ref().err().map(|e| format!("{e:#}")),
    }
}
