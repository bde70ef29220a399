//! What a run is made of before its first step, from the case: the resolved quantities,
//! the initial or resumed particles, the time-step criteria, the boundary and the
//! scheme, the output files. [`super::run`] and [`super::check`] call these in order.
use super::resume::{self, ResumePoint};
use super::Start;
use crate::case::Case;
use crate::io::{OutputFiles, OutputPaths};
use crate::parallel::comm;
use crate::petsc::Petsc;
use crate::physics::flows;
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::CellGrid;
use crate::physics::particles::{Particles, SchemeField};
use crate::physics::shifting::ParticleShifting;
use crate::physics::viscosity::ViscosityParams;
use crate::schemes::isph::Isph;
use crate::schemes::stability::StabilityLimits;
use crate::schemes::wcsph::balanced_start::BalancedStart;
use crate::schemes::wcsph::config::{WcsphConfig, WcsphStart};
use crate::schemes::wcsph::Wcsph;
use crate::schemes::{Scheme, SchemeKind, SchemePhysics};
use anyhow::Context as _;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

/// Resolved quantities of a case, as `--check` prints them.
#[derive(Debug, Clone, Copy)]
pub struct Resolved {
    pub particles: usize,
    pub boundary: usize,
    pub spacing: f64,
    pub h: f64,
    pub nu: f64,
}

impl Resolved {
    pub fn of<const D: usize>(case: &Case) -> Self {
        let lattice = case.lattice::<D>();
        let spacing = lattice.spacing();
        Resolved {
            particles: lattice.particle_count(),
            boundary: lattice.boundary_count(),
            spacing,
            h: case.sph.h_over_dx * spacing,
            nu: case.kinematic_viscosity(),
        }
    }
}

/// rayon threads per rank: `parallel.threads`, or the cores of the node shared by the
/// ranks on it.
pub fn threads_per_rank(case: &Case, comm: &SimpleCommunicator) -> usize {
    case.parallel.threads.unwrap_or_else(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let local_ranks = comm.split_shared(comm.rank()).size() as usize;
        (cores / local_ranks.max(1)).max(1)
    })
}

/// The particle fields the case's scheme declares.
pub fn scheme_fields(case: &Case) -> Vec<SchemeField> {
    match case.scheme {
        SchemeKind::Isph => case.isph.particle_fields(),
        SchemeKind::Wcsph => case.wcsph.particle_fields(case.flow.kind.has_axial_flow()),
    }
}

/// A new run would truncate the snapshots and diagnostics of one already in `paths`,
/// perhaps hours of work: that takes [`Start::Overwrite`] (collective).
pub fn refuse_to_replace(comm: &SimpleCommunicator, paths: &OutputPaths) -> anyhow::Result<()> {
    let local = if comm.rank() == 0 {
        let held: Vec<String> = [paths.particles(), paths.diagnostics()]
            .iter()
            .filter(|path| path.exists())
            .filter_map(|path| path.file_name())
            .map(|name| name.to_string_lossy().into_owned())
            .collect();
        if held.is_empty() {
            Ok(())
        } else {
            Err(anyhow::anyhow!(
                "{} already holds a run ({}): continue it with --resume, or replace it with \
                 --overwrite",
                paths.dir.display(),
                held.join(", ")
            ))
        }
    } else {
        Ok(())
    };
    comm::agree(comm, local)
}

/// Lattice sites `--check` samples for the initial vmax, at most.
const CHECK_SAMPLE: usize = 200_000;

/// Every how many lattice ids `--check` builds (1 in k, at most [`CHECK_SAMPLE`]), so
/// that even the largest lattice is checked in a moment.
pub fn check_stride(particles: usize) -> usize {
    particles.div_ceil(CHECK_SAMPLE).max(1)
}

/// The particles at t = 0 with the scheme's fields (every `stride`-th site of this
/// rank's share), or, with [`Start::Resume`], those of the last snapshot and where the
/// run resumes (collective).
pub fn initial_state<const D: usize>(
    comm: &SimpleCommunicator,
    case: &Case,
    start: Start,
    stride: usize,
) -> anyhow::Result<(Particles<D>, Option<ResumePoint>)> {
    let (rank, ranks) = (comm.rank() as usize, comm.size() as usize);
    let fields = scheme_fields(case);
    let paths = OutputPaths {
        dir: case.output_dir(),
    };
    if start == Start::Resume {
        let expected = case.lattice::<D>().particle_count();
        let loaded = resume::load::<D>(&paths, case, &fields, expected, (rank, ranks))
            .map_err(anyhow::Error::from);
        let (particles, point) = comm::agree(comm, loaded)?;
        log::info!(
            "resuming at t = {} (step {}) from {}",
            point.time,
            point.step,
            paths.particles().display()
        );
        return Ok((particles, Some(point)));
    }
    let lattice = case.lattice::<D>();
    let mut particles =
        flows::initial_particles::<D>(&case.flow, lattice.as_ref(), rank, ranks * stride);
    particles.declare(&fields);
    Ok((particles, None))
}

/// The vmax of the flow as given: the sound speed's and the blow-up rule's. A balanced
/// start changes the first snapshot's (by the wall's image flow, about 1%), so a resumed
/// balanced run takes it from the given flow again, not from that snapshot (collective).
pub fn initial_vmax<const D: usize>(
    comm: &SimpleCommunicator,
    case: &Case,
    particles: &Particles<D>,
    resumed_from: Option<ResumePoint>,
) -> f64 {
    let balanced = case.scheme == SchemeKind::Wcsph && case.wcsph.start == WcsphStart::Balanced;
    match resumed_from {
        Some(point) if !balanced => point.initial_vmax,
        Some(_) => {
            let (rank, ranks) = (comm.rank() as usize, comm.size() as usize);
            let lattice = case.lattice::<D>();
            let given = flows::initial_particles::<D>(&case.flow, lattice.as_ref(), rank, ranks);
            super::diagnostics::flow_diagnostics(comm, &given).vmax
        }
        None => super::diagnostics::flow_diagnostics(comm, particles).vmax,
    }
}

/// WCSPH's sound speed (None for ISPH).
pub fn sound_speed(case: &Case, initial_vmax: f64) -> anyhow::Result<Option<f64>> {
    Ok(match case.scheme {
        SchemeKind::Isph => None,
        SchemeKind::Wcsph => Some(case.wcsph.sound_speed(initial_vmax)?),
    })
}

/// The time-step criteria of the case's scheme; a fixed `time.dt` above the initial
/// state's stable step is warned about.
pub fn stability_limits(
    case: &Case,
    resolved: &Resolved,
    sound_speed: Option<f64>,
    initial_vmax: f64,
    rank: usize,
) -> StabilityLimits {
    let viscous_criterion = match case.scheme {
        SchemeKind::Isph => case.isph.viscous_criterion(),
        SchemeKind::Wcsph => true,
    };
    let limits = StabilityLimits {
        h: resolved.h,
        nu: resolved.nu,
        viscous_criterion,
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

/// What both schemes take from the case.
pub fn scheme_physics<const D: usize>(
    case: &Case,
    kernel: Kernel<D>,
    resolved: &Resolved,
) -> SchemePhysics<D> {
    SchemePhysics {
        viscosity: case.sph.viscosity,
        params: ViscosityParams {
            kernel,
            nu: resolved.nu,
        },
        shifting: ParticleShifting::of_kind(
            case.sph.shifting,
            case.sph.shifting_coefficient,
            kernel,
        ),
        axial: case.flow.kind.has_axial_flow(),
        spacing: resolved.spacing,
        rest_density: case.flow.density,
        cfl: case.time.cfl,
    }
}

/// The warnings of a scheme about a configuration it runs (rank 0 logs them).
pub fn warn_cautions(case: &Case, rank: usize) {
    let caution = match case.scheme {
        SchemeKind::Isph => None,
        SchemeKind::Wcsph => WcsphConfig::caution(case.sph.viscosity, case.sph.shifting),
    };
    if let Some(caution) = caution.filter(|_| rank == 0) {
        log::warn!("{caution}");
    }
}

/// The case's scheme, built by its own constructor from its table.
pub fn build_scheme<'p, const D: usize>(
    case: &Case,
    physics: SchemePhysics<D>,
    petsc: &'p Petsc<'_>,
    comm: &'p SimpleCommunicator,
    sound_speed: Option<f64>,
    resumed: bool,
) -> anyhow::Result<Box<dyn Scheme<D> + 'p>> {
    Ok(match case.scheme {
        SchemeKind::Isph => Box::new(Isph::new(&case.isph, physics, petsc, comm)?),
        SchemeKind::Wcsph => {
            let kernel = physics.params.kernel;
            // There is no initial state to balance in a resumed run.
            let start = match case.wcsph.start {
                WcsphStart::Balanced if !resumed => Some(BalancedStart::new(
                    petsc,
                    comm,
                    &case.wcsph.balanced_start_solver,
                    kernel,
                    CellGrid::around(case.lattice::<D>().bounds(), &kernel, 0.0),
                )?),
                _ => None,
            };
            let sound_speed = sound_speed.expect("resolved for WCSPH");
            Box::new(Wcsph::new(&case.wcsph, physics, sound_speed, start))
        }
    })
}

/// The solver the unprefixed PETSc solver options (`-ksp_type`, `-pc_type`, ...) reached
/// before each solver had its own prefix, and still reach for one more release, each
/// named in a warning line: ISPH's pressure solver, or WCSPH's balanced start.
pub fn route_unprefixed_solver_options(
    petsc: &Petsc,
    case: &Case,
    resumed: bool,
    rank: usize,
) -> anyhow::Result<()> {
    let (prefix, solver) = match case.scheme {
        SchemeKind::Isph => (
            crate::schemes::isph::PRESSURE_OPTIONS_PREFIX,
            "pressure solver",
        ),
        SchemeKind::Wcsph if case.wcsph.start == WcsphStart::Balanced && !resumed => (
            crate::schemes::wcsph::balanced_start::OPTIONS_PREFIX,
            "balanced start's solver",
        ),
        SchemeKind::Wcsph => return Ok(()),
    };
    for (old, new) in petsc.prefix_solver_options(prefix)? {
        if rank == 0 {
            log::warn!(
                "{old} is now {new}: an unprefixed solver option reaches the {solver} for one \
                 more release"
            );
        }
    }
    Ok(())
}

/// The output files, new or (resumed) reopened after the resumed step (collective).
pub fn open_output(
    comm: &SimpleCommunicator,
    case: &Case,
    resumed_from: Option<ResumePoint>,
) -> anyhow::Result<OutputFiles> {
    let paths = OutputPaths {
        dir: case.output_dir(),
    };
    match resumed_from {
        // Every rank has read the files; only now may rank 0 rewrite them.
        Some(point) => {
            comm.barrier();
            OutputFiles::resume(comm, paths, point.step, point.time)
        }
        None => {
            let case_toml = toml::to_string(case).context("cannot write the case as TOML")?;
            OutputFiles::create(comm, paths, &case_toml)
        }
    }
}
