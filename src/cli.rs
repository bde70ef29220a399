//! Command line: `isph [OPTIONS] <CASE.toml> [-- <PETSc options>]`, run under `mpirun`.
use crate::case::{Case, CaseError, Scheme as SchemeKind};
use crate::decomp::Decomposition;
use crate::init;
use crate::io::{OutputPaths, Summary};
use crate::isph::{preconditioner_cutoff, Isph, PressureSolver};
use crate::kernel::GaussianKernel;
use crate::neighbors::CellGrid;
use crate::petsc::Petsc;
use crate::progress::{self, Progress};
use crate::simulation::{self, Context, Outcome, Output, RunTotals, Scheme};
use crate::stop::StopRequest;
use crate::timestep::StabilityLimits;
use crate::viscosity::ViscosityParams;
use crate::wcsph::{TaitEquationOfState, Wcsph};
use anyhow::Context as _;
use clap::Parser;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::SVector;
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
    #[arg(long = "set", value_name = "KEY=VALUE")]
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
        eprintln!("error: MPI could not be initialised");
        return ExitCode::FAILURE;
    };
    let world = universe.world();
    progress::init_logging(world.rank());
    let result = execute(&args, &universe, &world);
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            if world.rank() == 0 {
                eprintln!("error: {error:#}");
            }
            ExitCode::FAILURE
        }
    }
}

/// Resolved quantities of a case, as `--check` prints them.
struct Resolved {
    particles: usize,
    boundary: usize,
    spacing: f64,
    h: f64,
    nu: f64,
}

fn resolve(case: &Case) -> Resolved {
    let lattice = init::ring_lattice(case);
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

fn execute(
    args: &Args,
    universe: &mpi::environment::Universe,
    world: &SimpleCommunicator,
) -> anyhow::Result<()> {
    let wall = Instant::now();
    // First of all: a SIGUSR1 during the set-up (reading a large snapshot to resume
    // from takes seconds) then stops the run after its first step instead of killing it.
    let stop = StopRequest::on_sigusr1().context("cannot install the SIGUSR1 handler")?;
    let mut case = Case::load(&args.case, &args.set)?;
    if let Some(dir) = &args.output {
        case.output.dir = Some(dir.clone());
    }
    let ranks = world.size() as usize;
    let rank = world.rank() as usize;
    let threads = threads_per_rank(&case, world);
    // Ignore "already built": tests may call this twice in one process.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global();
    let resolved = resolve(&case);
    let kernel = GaussianKernel::<2>::new(resolved.h);
    let paths = OutputPaths {
        dir: case.output_dir(),
    };
    if !(args.resume || args.check || args.overwrite) {
        let local = if rank == 0 {
            refuse_to_replace(&paths)
        } else {
            Ok(())
        };
        crate::comm::agree(world, local)?;
    }
    let (mut particles, resumed_from) = if args.resume && !args.check {
        let loaded = crate::resume::load::<2>(&paths, &case, resolved.particles, rank, ranks)
            .map_err(anyhow::Error::from);
        let (particles, point) = crate::comm::agree(world, loaded)?;
        log::info!(
            "resuming at t = {} (step {}) from {}",
            point.time,
            point.step,
            paths.particles().display()
        );
        (particles, Some(point))
    } else {
        (init::initial_particles(&case, rank, ranks), None)
    };
    let initial_vmax = match resumed_from {
        Some(point) => point.initial_vmax,
        None => crate::diagnostics::flow_diagnostics(world, &particles).vmax,
    };
    let sound_speed = match case.scheme {
        SchemeKind::Isph => None,
        SchemeKind::Wcsph => Some(wcsph_sound_speed(&case, initial_vmax)?),
    };
    let limits = StabilityLimits {
        h: resolved.h,
        nu: resolved.nu,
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

    if args.check {
        let (dt, limit) = limits.dt(initial_vmax, 0.0);
        let steps = (case.time.end / dt).ceil() as usize;
        if rank == 0 {
            println!("case {} ({}): valid", case.name, args.case.display());
            println!(
                "scheme = {:?}, flow = {}, viscosity = {:?}",
                case.scheme, case.flow.kind, case.sph.viscosity
            );
            println!(
                "particles = {} ({} fixed boundary), rings = {}, spacing = {:.6}, h = {:.6} (h/dx = {}), support = {:.6}",
                resolved.particles, resolved.boundary, case.domain.rings, resolved.spacing, resolved.h,
                case.sph.h_over_dx, kernel.support_radius()
            );
            println!(
                "Re = {}, nu = {:.6e}, initial vmax = {:.6}",
                case.flow.reynolds, resolved.nu, initial_vmax
            );
            println!(
                "estimated dt = {dt:.6e} ({limit:?}), steps to t = {} about {steps}",
                case.time.end
            );
            match sound_speed {
                Some(c) => println!(
                    "sound speed = {c:.6}, initial Mach number = {:.4}, Tait gamma = 7",
                    initial_vmax / c
                ),
                None => println!(
                    "solver: ksp = {}, pc = {:?} (PETSc type {}), rtol = {:e}, reference = {:?}",
                    case.solver.ksp,
                    case.solver.pc,
                    crate::isph::petsc_preconditioner(case.solver.pc, ranks).0,
                    case.solver.rtol,
                    case.solver.pressure_reference
                ),
            }
            println!(
                "ranks = {ranks}, threads per rank = {threads}, output = {}",
                case.output_dir().display()
            );
            println!("{}", toml::to_string(&case).unwrap_or_default());
        }
        return Ok(());
    }

    let mut petsc_args = vec!["isph".to_string()];
    petsc_args.extend(args.petsc.iter().cloned());
    let petsc = Petsc::initialize(universe, &petsc_args).context("PETSc initialisation failed")?;
    let petsc_version = petsc.version().unwrap_or_default();
    let viscosity = ViscosityParams {
        kernel,
        nu: resolved.nu,
    };
    let mut scheme: Box<dyn Scheme<2> + '_> = match case.scheme {
        SchemeKind::Isph => Box::new(Isph::new(
            case.sph.viscosity,
            viscosity,
            PressureSolver::new(
                &petsc,
                world,
                &case.solver,
                ranks,
                preconditioner_cutoff(&kernel, case.solver.preconditioner_support),
            )?,
            case.solver.reuse_preconditioner_steps,
            case.time.cfl,
        )),
        SchemeKind::Wcsph => Box::new(Wcsph::new(
            case.sph.viscosity,
            viscosity,
            TaitEquationOfState::new(case.flow.density, sound_speed.expect("set for WCSPH")),
        )),
    };

    let margin = kernel.support_radius();
    let extent = SVector::<f64, 2>::repeat(case.domain.radius + margin);
    let grid = CellGrid::new(
        -extent,
        extent,
        kernel.support_radius() + scheme.neighbor_skin(),
    );
    let mut decomposition = Decomposition::new(grid, world);
    let mut output = match resumed_from {
        // Every rank has read the files; only now may rank 0 rewrite them.
        Some(point) => {
            world.barrier();
            Output::resume(world, paths, point.step, point.time)?
        }
        None => {
            let case_toml = toml::to_string(&case).context("cannot write the case as TOML")?;
            Output::create(world, paths, &case_toml)?
        }
    };
    log::info!(
        "{}: {} particles on {ranks} rank(s) x {threads} thread(s), h = {:.5}, nu = {:.5e}, output {}",
        case.name, resolved.particles, resolved.h, resolved.nu, output.paths.dir.display()
    );
    let context = Context {
        comm: world,
        case: &case,
        kernel,
        limits,
        resumed_from,
        stop: &stop,
    };
    let start_time = resumed_from.map_or(0.0, |p| p.time);
    let mut progress = Progress::new(rank == 0, start_time, case.time.end);
    let mut totals = RunTotals::default();
    let result = simulation::run(
        &context,
        scheme.as_mut(),
        &mut particles,
        &mut decomposition,
        &mut output,
        &mut progress,
        &mut totals,
    );
    progress.finish();
    // A misspelt or inapplicable PETSc option is silently ignored by PETSc: say so.
    if rank == 0 {
        for option in petsc.unused_options().unwrap_or_default() {
            log::warn!(
                "PETSc option {option} was never used: misspelt, or not read by this run's solver"
            );
        }
    }

    let wall_seconds = wall.elapsed().as_secs_f64();
    let steps_here = totals
        .steps
        .saturating_sub(resumed_from.map_or(0, |p| p.step));
    let iterations = &totals.ksp_iterations;
    let summary = Summary {
        case: case.name.clone(),
        scheme: format!("{:?}", case.scheme).to_lowercase(),
        viscosity: format!("{:?}", case.sph.viscosity),
        particles: resolved.particles,
        boundary_particles: resolved.boundary,
        ranks,
        threads_per_rank: threads,
        steps: totals.steps,
        final_time: totals.time,
        snapshots: output.snapshots(),
        wall_seconds,
        particle_steps_per_second: resolved.particles as f64 * steps_here as f64 / wall_seconds,
        resumed_from_time: resumed_from.map(|p| p.time),
        resumed_from_step: resumed_from.map(|p| p.step),
        run_wall_seconds: resumed_from.map_or(0.0, |p| p.elapsed_seconds) + wall_seconds,
        seconds: totals.seconds.clone(),
        mean_ksp_iterations: if iterations.is_empty() {
            0.0
        } else {
            iterations.iter().sum::<usize>() as f64 / iterations.len() as f64
        },
        max_ksp_iterations: iterations.iter().copied().max().unwrap_or(0),
        residual_norm: totals.residual_norm.unwrap_or("-").into(),
        max_true_residual: totals.max_true_residual,
        preconditioner: scheme.preconditioner(),
        krylov_operator: match case.scheme {
            SchemeKind::Isph => format!("{:?}", case.solver.operator).to_lowercase(),
            SchemeKind::Wcsph => "-".into(),
        },
        pressure_matrix_nonzeros: totals.matrix_nonzeros,
        preconditioner_support: (case.scheme == SchemeKind::Isph)
            .then_some(case.solver.preconditioner_support),
        preconditioner_matrix_nonzeros: totals.preconditioner_nonzeros,
        preconditioner_setups: totals.preconditioner_setups,
        neighbor_list_builds: totals.list_builds,
        petsc_version,
        h: resolved.h,
        spacing: resolved.spacing,
        nu: resolved.nu,
        completed: matches!(result, Ok(Outcome::Finished)),
        stopped_on_request: matches!(result, Ok(Outcome::Stopped)),
        error: result.as_ref().err().map(|e| format!("{e:#}")),
    };
    let written = if rank == 0 {
        summary
            .write(&output.paths.summary())
            .with_context(|| format!("cannot write {}", output.paths.summary().display()))
    } else {
        Ok(())
    };
    let written = crate::comm::agree(world, written);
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
    let solver = if iterations.is_empty() {
        String::new()
    } else {
        format!(
            "; mean KSP iterations {:.1} ({})",
            summary.mean_ksp_iterations, summary.preconditioner
        )
    };
    log::info!(
        "done: {} steps to t = {:.4} in {:.1} s{solver}; output in {}",
        totals.steps,
        totals.time,
        wall_seconds,
        output.paths.dir.display()
    );
    Ok(())
}
