//! Command line: `isph [OPTIONS] <CASE.toml> [-- <PETSc options>]`, run under `mpirun`:
//! the arguments, MPI start-up, logging, the panic hook and the exit code around the
//! library's [`crate::run::run`] and [`crate::run::check`].
use crate::case::Case;
use crate::run::progress;
use crate::run::{RunOptions, Start, StopRequest};
use anyhow::Context as _;
use clap::Parser;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::path::PathBuf;
use std::process::ExitCode;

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
        progress::write_line("error: MPI could not be initialised");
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
                progress::write_line(&format!("error: {}", message.trim_end()));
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
        progress::write_line(&format!("error: rank {rank} panicked; aborting all ranks"));
        report(info);
        SimpleCommunicator::world().abort(101);
    }));
}

/// The run, step by step: the SIGUSR1 handler (first of all: a SIGUSR1 during the
/// set-up, reading a large snapshot to resume from takes seconds, then stops the run
/// after its first step instead of killing it), the case, then the library's check or
/// run.
fn execute(
    args: &Args,
    universe: &mpi::environment::Universe,
    world: &SimpleCommunicator,
) -> anyhow::Result<()> {
    let stop = StopRequest::on_sigusr1().context("cannot install the SIGUSR1 handler")?;
    let case = load_case(args, world.rank())?;
    let start = if args.resume {
        Start::Resume
    } else if args.overwrite {
        Start::Overwrite
    } else {
        Start::New
    };
    let options = RunOptions {
        universe,
        comm: world,
        petsc_options: args.petsc.clone(),
        start,
        stop,
    };
    if args.check {
        let text = crate::run::check(&case, &options)?;
        if world.rank() == 0 {
            use std::io::Write as _;
            let text = format!(
                "case {} ({}): valid\n{text}",
                case.name,
                args.case.display()
            );
            // A closed pipe (`isph --check | head`) is no error of the case's.
            let _ = std::io::stdout().write_all(text.as_bytes());
        }
        return Ok(());
    }
    crate::run::run(&case, &options).map(|_| ())
}

/// The case file with `--set` and `-o` applied, checked; a key given under its name of
/// the previous release is named in one warning line (rank 0).
fn load_case(args: &Args, rank: i32) -> anyhow::Result<Case> {
    let parsed = Case::load(&args.case, &args.set)?;
    if rank == 0 {
        for line in &parsed.renamed {
            log::warn!("{line}");
        }
    }
    let mut case = parsed.case;
    if let Some(dir) = &args.output {
        case.output.dir = Some(dir.clone());
    }
    Ok(case)
}
