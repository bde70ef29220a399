//! Command line: `isph [OPTIONS] <CASE.toml> [-- <PETSc options>]`, run under `mpirun`.
use crate::schemes::wcsph::balanced_start::BalancedStart;
use crate::case::{Case, CaseError, SchemeKind, ViscousStep, WcsphStart};
use crate::parallel::decomposition::Decomposition;
use crate::physics::equation_of_state::TaitEquationOfState;
use crate::physics::flows;
use crate::io::{OutputFiles, OutputPaths, Summary};
use crate::schemes::isph::{preconditioner_cutoff, Isph, PressureSolver, ViscousSolver};
use crate::physics::kernel::GaussianKernel;
use crate::physics::neighbors::CellGrid;
use crate::physics::operators::ArtificialStress;
use crate::physics::particles::{Particles, SchemeField};
use crate::petsc::Petsc;
use crate::run::progress::{self, Progress};
use crate::run::resume::ResumePoint;
use crate::schemes::{Context, Scheme};
use crate::physics::shifting::ParticleShifting;
use crate::run::time_loop::{self, Outcome, RunTotals};
use crate::run::stop::StopRequest;
use crate::schemes::stability::StabilityLimits;
use crate::physics::viscosity::ViscosityParams;
use crate::schemes::wcsph::Wcsph;
use anyhow::Context as _;
use clap::Parser;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// ISPH/WCSPH solver for viscous vortex flows (PETSc + MPI).
#[derive(Debug, Parser)]
#[command(
    name = "isph",
    version,
    about,
    after_help = "Run in parallel as `mpirun -n N isph case.toml`. Options after `--`, and the PETSC_OPTIONS environment variable, go to PETSc (e.g. -- -ksp_monitor -log_view)."
)]
pub struct Args {
    /// Case file (TOML), e.g. cases/lamb_oseen_dipole.toml.
    pub case: PathBuf,
    /// Override a case value by dotted key, e.g. --set domain.rings=60 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", allow_hyphen_values = true)]
    pub set: Vec<String>,
    /// Output directory (overrides output.dir).
    #[arg(short, long, value_name = "DIR")]
    pub output: Option<PathBuf>,
    /// Validate the case, print the resolved configuration and exit.
    #[arg(long)]
    pub check: bool,
    /// Continue the run in the output directory from its last snapshot (same case; the
    /// end time may be later). Steps after that snapshot are done again.
    #[arg(long)]
    pub resume: bool,
    /// Start a new run even if the output directory holds one (its snapshots and
    /// diagnostics are replaced). Without it, such a run is refused.
    #[arg(long, conflicts_with = "resume")]
    pub overwrite: bool,
    /// Options for PetscInitialize (after `--`).
    #[arg(last = true, value_name = "PETSC_OPTIONS")]
    pub petsc: Vec<String>,
}

/// Parses the command line, runs, and returns the process exit code. Errors are printed
/// once (by rank 0) as one line.
pub fn run() -> ExitCode {
    let args = Args::parse();
    let Some(universe) = mpi::initialize() else {
        crate::run::progress::write_line("error: MPI could not be initialised");
        return ExitCode::FAILURE;
    };
    let world = universe.world();
    progress::init_logging(world.rank());
    abort_all_ranks_on_panic();
    let result = execute(&args, &universe, &world);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            if world.rank() == 0 {
                // One line, whatever a library put in its message (HDF5's have newlines).
                let message = format!("{error:#}").replace('\n', " ");
                crate::run::progress::write_line(&format!("error: {}", message.trim_end()));
            }
            // A failed HDF5 write (a full disk) leaves dataset ids that HDF5's clean-up in
            // MPI_Finalize crashes on; every rank has the error (agreed), so each ends
            // here, without MPI_Finalize, rather than with a segmentation fault.
            if error.chain().any(|cause| cause.is::<hdf5::Error>()) {
                std::process::exit(1);
            }
            ExitCode::FAILURE
        }
    }
}

/// A panic on one rank ends every rank: after the usual message (which names the
/// thread and place), MPI_Abort. Unwinding instead would reach MPI_Finalize while the
/// other ranks wait in a collective, and the job would hang.
fn abort_all_ranks_on_panic() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let rank = SimpleCommunicator::world().rank();
        crate::run::progress::write_line(&format!("error: rank {rank} panicked; aborting all ranks"));
        report(info);
        SimpleCommunicator::world().abort(101);
    }));
}

/// Resolved quantities of a case, as `--check` prints them.
#[derive(Debug, Clone, Copy)]
struct Resolved {
    particles: usize,
    boundary: usize,
    spacing: f64,
    h: f64,
    nu: f64,
}

fn resolve(case: &Case) -> Resolved {
    let lattice = case.lattice();
    let spacing = lattice.spacing();
    Resolved {
        particles: lattice.particle_count(),
        boundary: lattice.boundary_count(),
        spacing,
        h: case.sph.h_over_dx * spacing,
        nu: case.kinematic_viscosity(),
    }
}

/// WCSPH's numerical sound speed: `wcsph.sound_speed`, or 10 × the initial maximum speed;
/// a Mach number above 0.3 is refused unless `wcsph.force`.
fn wcsph_sound_speed(case: &Case, initial_vmax: f64) -> Result<f64, CaseError> {
    let speed = match case.wcsph.sound_speed {
        Some(c) => c,
        None if initial_vmax > 0.0 => 10.0 * initial_vmax,
        None => {
            return Err(CaseError::Invalid {
                key: "wcsph.sound_speed".into(),
                value: "unset".into(),
                allowed: "required when the initial flow is at rest".into(),
            })
        }
    };
    let mach = initial_vmax / speed;
    if mach > 0.3 && !case.wcsph.force {
        return Err(CaseError::Invalid {
            key: "wcsph.sound_speed".into(),
            value: speed.to_string(),
            allowed: format!(
                "initial Mach number {mach:.3} > 0.3; raise the sound speed or set wcsph.force = true"
            ),
        });
    }
    Ok(speed)
}

/// A new run would truncate the snapshots and diagnostics of one already in `paths`,
/// perhaps hours of work: that takes `--overwrite`.
fn refuse_to_replace(paths: &OutputPaths) -> anyhow::Result<()> {
    let held: Vec<String> = [paths.particles(), paths.diagnostics()]
        .iter()
        .filter(|path| path.exists())
        .filter_map(|path| path.file_name())
        .map(|name| name.to_string_lossy().into_owned())
        .collect();
    if held.is_empty() {
        return Ok(());
    }
    anyhow::bail!(
        "{} already holds a run ({}): continue it with --resume, or replace it with \
         --overwrite",
        paths.dir.display(),
        held.join(", ")
    )
}

fn threads_per_rank(case: &Case, world: &SimpleCommunicator) -> usize {
    case.parallel.threads.unwrap_or_else(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let local_ranks = world.split_shared(world.rank()).size() as usize;
        (cores / local_ranks.max(1)).max(1)
    })
}

/// The run, step by step: the case, the initial (or resumed) state, the scheme, the time
/// loop, the summary. Everything after reading the case is generic over the dimension,
/// chosen here once.
fn execute(
    args: &Args,
    universe: &mpi::environment::Universe,
    world: &SimpleCommunicator,
) -> anyhow::Result<()> {
    let wall = Instant::now();
    // First of all: a SIGUSR1 during the set-up (reading a large snapshot to resume
    // from takes seconds) then stops the run after its first step instead of killing it.
    let stop = StopRequest::on_sigusr1().context("cannot install the SIGUSR1 handler")?;
    let case = load_case(args)?;
    let setup = Setup {
        args,
        universe,
        world,
        stop: &stop,
        wall,
    };
    match case.dimension {
        2 => run_in::<2>(&setup, &case),
        3 => run_in::<3>(&setup, &case),
        other => unreachable!("dimension {other} is refused by the case validation"),
    }
}

/// What every step of [`run_in`] shares.
struct Setup<'a> {
    args: &'a Args,
    universe: &'a mpi::environment::Universe,
    world: &'a SimpleCommunicator,
    stop: &'a StopRequest,
    wall: Instant,
}

/// The case file with `--set` and `-o` applied, validated.
fn load_case(args: &Args) -> anyhow::Result<Case> {
    let mut case = Case::load(&args.case, &args.set)?;
    if let Some(dir) = &args.output {
        case.output.dir = Some(dir.clone());
    }
    Ok(case)
}

/// The particle fields the case's scheme declares.
fn scheme_fields(case: &Case) -> Vec<SchemeField> {
    match case.scheme {
        SchemeKind::Isph => {
            crate::schemes::isph::particle_fields(case.sph.density_relaxation != 0.0).to_vec()
        }
        SchemeKind::Wcsph => {
            let mut fields =
                crate::schemes::wcsph::particle_fields(case.flow_kind().has_axial_flow()).to_vec();
            if case.wcsph.start == WcsphStart::Balanced {
                fields.extend_from_slice(crate::schemes::wcsph::balanced_start::PARTICLE_FIELDS);
            }
            fields
        }
    }
}

fn run_in<const D: usize>(setup: &Setup, case: &Case) -> anyhow::Result<()> {
    let (args, world) = (setup.args, setup.world);
    let (rank, ranks) = (world.rank() as usize, world.size() as usize);
    let threads = threads_per_rank(case, world);
    // Ignore "already built": tests may call this twice in one process.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global();
    let resolved = resolve(case);
    let kernel = GaussianKernel::<D>::new(resolved.h);
    let paths = OutputPaths {
        dir: case.output_dir(),
    };
    if !(args.resume || args.check || args.overwrite) {
        let local = if rank == 0 {
            refuse_to_replace(&paths)
        } else {
            Ok(())
        };
        crate::parallel::comm::agree(world, local)?;
    }
    let (mut particles, resumed_from) = initial_state::<D>(setup, case, &paths, &resolved)?;
    // The vmax of the flow as given: the sound speed's and the blow-up rule's. A balanced
    // start changes the first snapshot's (by the wall's image flow, about 1%), so a
    // resumed balanced run takes it from the given flow again, not from that snapshot.
    let balanced = case.scheme == SchemeKind::Wcsph && case.wcsph.start == WcsphStart::Balanced;
    let initial_vmax = match resumed_from {
        Some(point) if !balanced => point.initial_vmax,
        Some(_) => {
            let given = flows::initial_particles::<D>(case, rank, ranks);
            crate::run::diagnostics::flow_diagnostics(world, &given).vmax
        }
        None => crate::run::diagnostics::flow_diagnostics(world, &particles).vmax,
    };
    let sound_speed = match case.scheme {
        SchemeKind::Isph => None,
        SchemeKind::Wcsph => Some(wcsph_sound_speed(case, initial_vmax)?),
    };
    let limits = stability_limits(case, &resolved, sound_speed, initial_vmax, rank);
    if args.check {
        if rank == 0 {
            print_check(
                setup,
                case,
                &resolved,
                &kernel,
                &limits,
                initial_vmax,
                threads,
            );
        }
        return Ok(());
    }

    let mut petsc_args = vec!["isph".to_string()];
    petsc_args.extend(args.petsc.iter().cloned());
    let petsc =
        Petsc::initialize(setup.universe, &petsc_args).context("PETSc initialisation failed")?;
    let start = Start {
        sound_speed,
        resumed: resumed_from.is_some(),
    };
    let mut scheme = build_scheme(case, &petsc, world, kernel, &resolved, start)?;
    let grid = CellGrid::of_domain(case.domain.radius, &kernel, scheme.neighbor_skin());
    let mut decomposition = Decomposition::new(grid, world);
    let mut output = open_output(world, case, paths, resumed_from)?;
    log::info!(
        "{}: {} particles on {ranks} rank(s) x {threads} thread(s), h = {:.5}, nu = {:.5e}, output {}",
        case.name, resolved.particles, resolved.h, resolved.nu, output.paths.dir.display()
    );
    let context = Context {
        comm: world,
        case,
        kernel,
        limits,
        resumed_from,
        stop: setup.stop,
    };
    let start_time = resumed_from.map_or(0.0, |p| p.time);
    let mut progress = Progress::new(rank == 0, start_time, case.time.end);
    let mut totals = RunTotals::default();
    let result = time_loop::run(
        &context,
        scheme.as_mut(),
        &mut particles,
        &mut decomposition,
        &mut output,
        &mut progress,
        &mut totals,
    );
    progress.finish();
    warn_unused_petsc_options(&petsc, rank);
    let ending = Ending {
        resolved: &resolved,
        threads,
        resumed_from,
        petsc_version: petsc.version().unwrap_or_default(),
    };
    let summary = summarize(
        setup,
        case,
        &ending,
        scheme.as_ref(),
        &output,
        &totals,
        &result,
    );
    let written = if rank == 0 {
        summary
            .write(&output.paths.summary())
            .with_context(|| format!("cannot write {}", output.paths.summary().display()))
    } else {
        Ok(())
    };
    let written = crate::parallel::comm::agree(world, written);
    let outcome = result?;
    written?;
    if outcome == Outcome::Stopped {
        log::info!(
            "stopped on request (SIGUSR1) at t = {} (step {}) after a snapshot; continue with --resume",
            totals.time,
            totals.steps
        );
        return Ok(());
    }
    log::info!(
        "done: {} steps to t = {:.4} in {:.1} s{}; output in {}",
        totals.steps,
        totals.time,
        summary.wall_seconds,
        scheme.closing_note(),
        output.paths.dir.display()
    );
    Ok(())
}

/// The particles at t = 0 with the scheme's fields, or those of the last snapshot with
/// `--resume` and where the run resumes.
fn initial_state<const D: usize>(
    setup: &Setup,
    case: &Case,
    paths: &OutputPaths,
    resolved: &Resolved,
) -> anyhow::Result<(Particles<D>, Option<ResumePoint>)> {
    let world = setup.world;
    let (rank, ranks) = (world.rank() as usize, world.size() as usize);
    let fields = scheme_fields(case);
    if setup.args.resume && !setup.args.check {
        let loaded =
            crate::run::resume::load::<D>(paths, case, &fields, resolved.particles, (rank, ranks))
                .map_err(anyhow::Error::from);
        let (particles, point) = crate::parallel::comm::agree(world, loaded)?;
        log::info!(
            "resuming at t = {} (step {}) from {}",
            point.time,
            point.step,
            paths.particles().display()
        );
        return Ok((particles, Some(point)));
    }
    // --check builds a sample of at most CHECK_SAMPLE sites for the initial vmax (every
    // `stride`-th id), so that even the largest lattice is checked in a moment.
    let stride = check_stride(setup.args.check, resolved.particles);
    let mut particles = flows::initial_particles::<D>(case, rank, ranks * stride);
    particles.declare(&fields);
    Ok((particles, None))
}

/// Lattice sites `--check` samples for the initial vmax, at most.
const CHECK_SAMPLE: usize = 200_000;

/// Every how many lattice ids a run (1) or `--check` (1 in k) builds.
fn check_stride(check: bool, particles: usize) -> usize {
    if check {
        particles.div_ceil(CHECK_SAMPLE).max(1)
    } else {
        1
    }
}

/// The time-step criteria of the case; a fixed `time.dt` above the initial state's stable
/// step is warned about.
fn stability_limits(
    case: &Case,
    resolved: &Resolved,
    sound_speed: Option<f64>,
    initial_vmax: f64,
    rank: usize,
) -> StabilityLimits {
    let limits = StabilityLimits {
        h: resolved.h,
        nu: resolved.nu,
        viscous_criterion: case.time.viscosity == ViscousStep::Explicit,
        cfl: case.time.cfl,
        sound_speed,
        fixed: case.time.dt,
    };
    if let Some(fixed) = case.time.dt {
        let (stable, limit) = StabilityLimits {
            fixed: None,
            ..limits
        }
        .dt(initial_vmax, 0.0);
        if fixed > stable && rank == 0 {
            log::warn!(
                "time.dt = {fixed:.3e} is {:.3} times the initial state's stable step \
                 {stable:.3e} ({} limit at time.cfl = {}): the run may blow up",
                fixed / stable,
                format!("{limit:?}").to_lowercase(),
                case.time.cfl
            );
        }
    }
    limits
}

/// `--check`: the resolved configuration (rank 0).
fn print_check<const D: usize>(
    setup: &Setup,
    case: &Case,
    resolved: &Resolved,
    kernel: &GaussianKernel<D>,
    limits: &StabilityLimits,
    initial_vmax: f64,
    threads: usize,
) {
    use std::fmt::Write as _;
    use std::io::Write as _;
    let ranks = setup.world.size() as usize;
    let mut text = String::new();
    let (dt, limit) = limits.dt(initial_vmax, 0.0);
    let steps = (case.time.end / dt).ceil() as usize;
    let _ = writeln!(
        text,
        "case {} ({}): valid",
        case.name,
        setup.args.case.display()
    );
    let _ = writeln!(
        text,
        "scheme = {:?}, flow = {}, viscosity = {:?}",
        case.scheme, case.flow.kind, case.sph.viscosity
    );
    let _ = writeln!(
        text,
        "particles = {} ({} boundary, wall {}), rings = {}, spacing = {:.6}, h = {:.6} (h/dx = {}), support = {:.6}",
        resolved.particles, resolved.boundary, case.domain.wall.name(), case.domain.rings,
        resolved.spacing, resolved.h, case.sph.h_over_dx, kernel.support_radius()
    );
    let stride = check_stride(true, resolved.particles);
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
    let _ = match limits.sound_speed {
        Some(c) => writeln!(
            text,
            "sound speed = {c:.6}, initial Mach number = {:.4}, Tait gamma = 7",
            initial_vmax / c
        ),
        None => writeln!(
            text,
            "solver: ksp = {}, pc = {:?} (PETSc type {}), rtol = {:e}, reference = {:?}",
            case.solver.ksp,
            case.solver.pc,
            crate::schemes::isph::petsc_preconditioner(case.solver.pc, ranks).0,
            case.solver.rtol,
            case.solver.pressure_reference
        ),
    };
    let _ = writeln!(
        text,
        "ranks = {ranks}, threads per rank = {threads}, output = {}",
        case.output_dir().display()
    );
    let _ = writeln!(text, "{}", toml::to_string(case).unwrap_or_default());
    // A closed pipe (`isph --check | head`) is no error of the case's.
    let _ = std::io::stdout().write_all(text.as_bytes());
}

/// The case's scheme with its solver (ISPH) or equation of state (WCSPH).
/// What a scheme needs to know of how the run starts.
struct Start {
    /// WCSPH's c_s (None for ISPH).
    sound_speed: Option<f64>,
    /// The run continues from a snapshot: there is no initial state to balance.
    resumed: bool,
}

fn build_scheme<'p, const D: usize>(
    case: &Case,
    petsc: &'p Petsc<'_>,
    world: &'p SimpleCommunicator,
    kernel: GaussianKernel<D>,
    resolved: &Resolved,
    start: Start,
) -> anyhow::Result<Box<dyn Scheme<D> + 'p>> {
    let viscosity = ViscosityParams {
        kernel,
        nu: resolved.nu,
    };
    Ok(match case.scheme {
        SchemeKind::Isph => {
            let solver = PressureSolver::new(
                petsc,
                world,
                &case.solver,
                world.size() as usize,
                preconditioner_cutoff(&kernel, case.solver.preconditioner_support),
            )?;
            let viscous = match case.time.viscosity.implicit_weight() {
                None => None,
                Some(theta) => Some(ViscousSolver::new(petsc, world, theta)?),
            };
            Box::new(Isph::new(case, viscosity, solver, viscous))
        }
        SchemeKind::Wcsph => {
            // The start's solves are pressure solves: the case's solver and the pressure
            // solver's PETSc options.
            let balance = match case.wcsph.start {
                _ if start.resumed => None,
                WcsphStart::RestDensity => None,
                WcsphStart::Balanced => Some(BalancedStart {
                    solver: PressureSolver::new(
                        petsc,
                        world,
                        &case.solver,
                        world.size() as usize,
                        preconditioner_cutoff(&kernel, case.solver.preconditioner_support),
                    )?,
                }),
            };
            Box::new(Wcsph::new(
                case.sph.viscosity,
                viscosity,
                TaitEquationOfState::new(
                    case.flow.density,
                    start.sound_speed.expect("set for WCSPH"),
                ),
                ParticleShifting::of_kind(case.sph.shifting, case.sph.shifting_coefficient, kernel),
                case.wcsph.density_diffusion,
                ArtificialStress::new(case.wcsph.artificial_stress, &kernel, resolved.spacing),
                case.wcsph.pressure_gradient,
                balance,
            ))
        }
    })
}

/// The output files, new or (with `--resume`) reopened after the resumed step.
fn open_output(
    world: &SimpleCommunicator,
    case: &Case,
    paths: OutputPaths,
    resumed_from: Option<ResumePoint>,
) -> anyhow::Result<OutputFiles> {
    match resumed_from {
        // Every rank has read the files; only now may rank 0 rewrite them.
        Some(point) => {
            world.barrier();
            OutputFiles::resume(world, paths, point.step, point.time)
        }
        None => {
            let case_toml = toml::to_string(case).context("cannot write the case as TOML")?;
            OutputFiles::create(world, paths, &case_toml)
        }
    }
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
}

/// `summary.json` of the run, however it ended.
fn summarize<const D: usize>(
    setup: &Setup,
    case: &Case,
    ending: &Ending,
    scheme: &dyn Scheme<D>,
    output: &OutputFiles,
    totals: &RunTotals,
    result: &anyhow::Result<Outcome>,
) -> Summary {
    let resolved = ending.resolved;
    let resumed_from = ending.resumed_from;
    let wall_seconds = setup.wall.elapsed().as_secs_f64();
    let steps_here = totals
        .steps
        .saturating_sub(resumed_from.map_or(0, |p| p.step));
    Summary {
        case: case.name.clone(),
        scheme: format!("{:?}", case.scheme).to_lowercase(),
        viscosity: format!("{:?}", case.sph.viscosity),
        particles: resolved.particles,
        boundary_particles: resolved.boundary,
        ranks: setup.world.size() as usize,
        threads_per_rank: ending.threads,
        steps: totals.steps,
        final_time: totals.time,
        snapshots: output.snapshots(),
        wall_seconds,
        particle_steps_per_second: resolved.particles as f64 * steps_here as f64 / wall_seconds,
        resumed_from_time: resumed_from.map(|p| p.time),
        resumed_from_step: resumed_from.map(|p| p.step),
        run_wall_seconds: resumed_from.map_or(0.0, |p| p.elapsed_seconds) + wall_seconds,
        seconds: totals.seconds.clone(),
        scheme_summary: scheme.summary(),
        neighbor_list_builds: totals.list_builds,
        energy_gain: totals.energy_gain,
        petsc_version: ending.petsc_version.clone(),
        h: resolved.h,
        spacing: resolved.spacing,
        nu: resolved.nu,
        completed: matches!(result, Ok(Outcome::Finished)),
        stopped_on_request: matches!(result, Ok(Outcome::Stopped)),
        error: result.as_ref().err().map(|e| format!("{e:#}")),
    }
}
