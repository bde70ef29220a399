//! Case files (TOML): schema, `--set` overrides and validation.
//!
//! Unknown keys and out-of-range values are errors that name the key, the value and what
//! is allowed. Defaults are the paper's settings for the Lamb-Oseen dipole.
use crate::lattice::RingLattice;
use crate::operators::PressureGradientForm;
use crate::shifting::ShiftingKind;
use crate::viscosity::ViscosityModel;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a case could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    #[error("cannot read case file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("case file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid value for `{key}`: {value} ({allowed})")]
    Invalid {
        key: String,
        value: String,
        allowed: String,
    },
    #[error("--set {text}: {reason}")]
    Override { text: String, reason: String },
}

/// Which SPH formulation runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SchemeKind {
    /// Incompressible SPH, projection method (sections II, VI).
    Isph,
    /// Weakly compressible SPH (section V).
    Wcsph,
}

/// The initial flow (`flow.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlowKind {
    /// Counter-rotating Lamb-Oseen dipole, eqs. (14)-(15).
    LambOseenDipole,
    /// The same dipole with the axial flow of eq. (18), W (e^{-r₋²} + e^{-r₊²})
    /// (section VII).
    BatchelorDipole,
    /// One Batchelor vortex at the origin: Lamb-Oseen swirl and the axial flow W e^{-r²}
    /// (exact viscous decay known).
    Batchelor,
    /// One Lamb-Oseen vortex at the origin (exact viscous decay known).
    LambOseen,
    /// Fluid at rest.
    Still,
}

impl FlowKind {
    fn parse(text: &str) -> Option<FlowKind> {
        match text {
            "lamb_oseen_dipole" => Some(FlowKind::LambOseenDipole),
            "batchelor_dipole" => Some(FlowKind::BatchelorDipole),
            "batchelor" => Some(FlowKind::Batchelor),
            "lamb_oseen" => Some(FlowKind::LambOseen),
            "still" => Some(FlowKind::Still),
            _ => None,
        }
    }

    /// The pair of vortices at (±x₀, 0), with or without axial flow.
    pub fn is_dipole(self) -> bool {
        matches!(self, FlowKind::LambOseenDipole | FlowKind::BatchelorDipole)
    }

    /// A flow with axial velocity (`flow.axial_velocity` applies).
    pub fn has_axial_flow(self) -> bool {
        matches!(self, FlowKind::BatchelorDipole | FlowKind::Batchelor)
    }

    pub fn name(self) -> &'static str {
        match self {
            FlowKind::LambOseenDipole => "lamb_oseen_dipole",
            FlowKind::BatchelorDipole => "batchelor_dipole",
            FlowKind::Batchelor => "batchelor",
            FlowKind::LambOseen => "lamb_oseen",
            FlowKind::Still => "still",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flow {
    pub kind: String,
    /// Swirl parameter q; each vortex has circulation Γ = 2πq.
    #[serde(default = "defaults::swirl")]
    pub swirl: f64,
    /// x₀: the vortices sit at (±x₀, 0).
    #[serde(default = "defaults::half_separation")]
    pub half_separation: f64,
    /// Re = Γ/ν.
    #[serde(default = "defaults::reynolds")]
    pub reynolds: f64,
    /// ρ₀.
    #[serde(default = "defaults::density")]
    pub density: f64,
    /// W, the peak axial velocity of each Batchelor vortex (eq. (18)); the swirl ratio is
    /// q/W (the paper's 0.5 with the defaults q = 0.5, W = 1). Only for the Batchelor flows.
    #[serde(default = "defaults::axial_velocity")]
    pub axial_velocity: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// R, radius of the circular domain.
    #[serde(default = "defaults::radius")]
    pub radius: f64,
    /// nr, number of rings (Δp = R/nr).
    #[serde(default = "defaults::rings")]
    pub rings: usize,
    /// Outermost rings made of dummy particles.
    #[serde(default = "defaults::boundary_rows")]
    pub boundary_rows: usize,
    /// What the dummy particles do.
    #[serde(default)]
    pub wall: Wall,
}

/// `domain.wall`: what the dummy particles of the outermost rings do.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Wall {
    /// At rest: a no-slip, impermeable wall (the paper's).
    #[default]
    Resting,
    /// Carrying, and moving with, the velocity the current vorticity induces in the
    /// unbounded plane ([`crate::far_field`]): a boundary that behaves like the unbounded
    /// plane.
    FarField,
}

impl Wall {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            Wall::Resting => "resting",
            Wall::FarField => "far_field",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    Gaussian,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sph {
    #[serde(default = "defaults::kernel")]
    pub kernel: KernelKind,
    /// k in h = k·Δp.
    #[serde(default = "defaults::h_over_dx")]
    pub h_over_dx: f64,
    #[serde(default = "defaults::viscosity")]
    pub viscosity: ViscosityModel,
    /// Particle shifting (none: the paper's schemes).
    #[serde(default)]
    pub shifting: ShiftingKind,
    /// A of the Fickian shift δr = -A h |v| Δt ∇C.
    #[serde(default = "defaults::shifting_coefficient")]
    pub shifting_coefficient: f64,
    /// The SPH gradient of ISPH's projection (the divergence of v* and the pressure
    /// gradient): the paper's difference form, or kernel-gradient corrected.
    #[serde(default)]
    pub gradient: SphGradient,
    /// γ of ISPH's density-invariance source (a property of the particles' spacing,
    /// so a resumed run keeps it): the fraction of each particle's
    /// kernel-sum density error (against its own initial value) the projection removes
    /// in one step, as a divergence γ(1 − Cₐ/Cₐ⁰)/Δt added to that of v* (0: the paper's
    /// divergence-free projection).
    #[serde(default)]
    pub density_relaxation: f64,
}

/// `sph.gradient`: the divergence and pressure gradient of ISPH's projection.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SphGradient {
    /// Σᵦ Vᵦ (fᵦ − fₐ) ∇ₐWₐᵦ (the paper's): exact for a linear field only where the
    /// particles are ordered.
    #[default]
    Difference,
    /// The difference form times the inverse of the same sum of the positions (Bonet
    /// and Lok 1999, [`crate::operators::correction_inverses`]): exact for every linear
    /// field on any particle arrangement.
    Corrected,
}

impl SphGradient {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            SphGradient::Difference => "difference",
            SphGradient::Corrected => "corrected",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Time {
    #[serde(default = "defaults::end")]
    pub end: f64,
    #[serde(default = "defaults::cfl")]
    pub cfl: f64,
    /// Fixed time step instead of the stability criteria.
    pub dt: Option<f64>,
    /// Stop after this many steps even if `end` is not reached (benchmarks).
    pub max_steps: Option<usize>,
    /// How ISPH takes the viscous term: explicitly (the paper's, and the default) or
    /// implicitly, which lifts the viscous time-step criterion.
    #[serde(default)]
    pub viscosity: ViscousStep,
    /// The ISPH pressure projection: the paper's (standard) or incremental.
    #[serde(default)]
    pub projection: Projection,
}

/// `time.projection`: what the ISPH pressure Poisson equation solves for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Projection {
    /// The pressure itself, from the intermediate velocity of the viscous term alone
    /// (the paper's scheme).
    #[default]
    Standard,
    /// The pressure's change over the step, from an intermediate velocity that already
    /// carries the previous pressure's gradient (Goda 1979; van Kan 1986).
    Incremental,
    /// The same with the previous pressure's particle-scale part filtered out first
    /// ([`crate::operators::shepard_average`]): the increment's equation restores what the
    /// filter takes from the smooth part, and the modes the SPH gradient cannot see no
    /// longer pile up over the steps.
    IncrementalFiltered,
}

impl Projection {
    /// Whether v* carries the previous pressure's gradient and the equation is solved
    /// for the increment.
    pub fn is_incremental(self) -> bool {
        self != Projection::Standard
    }

    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            Projection::Standard => "standard",
            Projection::Incremental => "incremental",
            Projection::IncrementalFiltered => "incremental_filtered",
        }
    }
}

/// `time.viscosity`: how the ISPH intermediate velocity takes the viscous term.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViscousStep {
    /// v* = vⁿ + Δt Π(vⁿ), under the viscous criterion Δt ≤ CFL h²/ν.
    #[default]
    Explicit,
    /// (I - Δt Π) v* = vⁿ (backward Euler), solved with its own PETSc KSP (options
    /// prefix `viscous_`); no viscous criterion.
    Implicit,
    /// (I - Δt Π/2) v* = vⁿ + Δt Π(vⁿ)/2 (Crank-Nicolson, second order in Δt), with the
    /// same solver; no viscous criterion.
    CrankNicolson,
}

impl ViscousStep {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            ViscousStep::Explicit => "explicit",
            ViscousStep::Implicit => "implicit",
            ViscousStep::CrankNicolson => "crank_nicolson",
        }
    }

    /// θ of the θ-scheme (1 backward Euler, ½ Crank-Nicolson); None for the explicit step.
    pub fn implicit_weight(self) -> Option<f64> {
        match self {
            ViscousStep::Explicit => None,
            ViscousStep::Implicit => Some(1.0),
            ViscousStep::CrankNicolson => Some(0.5),
        }
    }
}

/// Preconditioner choice (`solver.pc`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preconditioner {
    None,
    Jacobi,
    /// Incomplete Cholesky; on more than one rank block Jacobi with ICC on each block.
    Icc,
    Gamg,
    /// hypre BoomerAMG.
    Hypre,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PressureReference {
    /// p = 0 at the particle initially at the centre (the paper's choice).
    PinCenter,
    /// Constant null space attached to the matrix; right-hand side made consistent. The
    /// pressure is then shifted to p = 0 at the initial centre particle: the same field
    /// as `PinCenter` (to the solver's tolerance), which ICC needs ~11% fewer iterations
    /// to reach.
    Nullspace,
}

/// How the Krylov iterations multiply by the pressure matrix A (the preconditioner is
/// always built from the assembled AIJ matrix).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Operator {
    /// A shell matrix storing the upper triangle of each rank's diagonal block once and
    /// using each entry for both aᵢⱼ and aⱼᵢ ([`crate::petsc::SymmetricOperator`]): about
    /// half the memory traffic of AIJ's MatMult.
    Symmetric,
    /// PETSc's MatMult on the assembled AIJ matrix.
    Aij,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialGuess {
    Zero,
    /// The previous step's pressure.
    Previous,
}

/// Which residual norm `solver.rtol` is measured in (KSPSetNormType).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualNorm {
    /// ‖B r‖ ≤ rtol ‖B b‖, B the preconditioner: PETSc's default for CG. Each
    /// preconditioner then measures a different norm, and with a nonzero initial guess
    /// PETSc applies B once more per solve to find ‖B b‖.
    Preconditioned,
    /// ‖r‖ = ‖b - A p‖ ≤ rtol ‖b‖: the same accuracy whatever the preconditioner (the
    /// paper's, whose CG had none), and one to two fewer applications of B per solve.
    Unpreconditioned,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverConfig {
    #[serde(default = "defaults::ksp")]
    pub ksp: String,
    #[serde(default = "defaults::pc")]
    pub pc: Preconditioner,
    #[serde(default = "defaults::rtol")]
    pub rtol: f64,
    #[serde(default = "defaults::atol")]
    pub atol: f64,
    #[serde(default = "defaults::max_iterations")]
    pub max_iterations: usize,
    /// The norm `rtol` applies to.
    #[serde(default = "defaults::residual_norm")]
    pub residual_norm: ResidualNorm,
    #[serde(default = "defaults::pressure_reference")]
    pub pressure_reference: PressureReference,
    #[serde(default = "defaults::initial_guess")]
    pub initial_guess: InitialGuess,
    #[serde(default = "defaults::operator")]
    pub operator: Operator,
    /// Build the preconditioner at most every this many steps and reuse it in between
    /// (KSPSetReusePreconditioner); 1 builds it every step.
    #[serde(default = "defaults::reuse_preconditioner_steps")]
    pub reuse_preconditioner_steps: usize,
    /// Radius, in units of h, of the pairs kept in the matrix the preconditioner is built
    /// from: the eq. (9) Laplacian over pairs closer than this (so still with zero row
    /// sums). CG always multiplies by the whole matrix, so the solution is the same to
    /// the tolerance; only the preconditioner changes. 3 (the kernel support, default):
    /// the preconditioner is built from A itself.
    #[serde(default = "defaults::preconditioner_support")]
    pub preconditioner_support: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Output directory; default `out/<name>`.
    pub dir: Option<PathBuf>,
    /// Simulated time between snapshots.
    #[serde(default = "defaults::interval")]
    pub interval: f64,
    /// Simulated time between measurements of the vorticity (x_c, y_c, circulation,
    /// enstrophy and the energy budget of `diagnostics.csv`); 0: every step. Snapshots,
    /// stops and the end always have it.
    #[serde(default)]
    pub vorticity_interval: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parallel {
    /// rayon threads per rank; default: cores / ranks on the node.
    pub threads: Option<usize>,
    /// Neighbour-list builds between load re-balancing of the Hilbert-curve partition
    /// (particles change ranks only when the lists are rebuilt: every step for ISPH
    /// without preconditioner reuse, every few steps with a list skin).
    #[serde(default = "defaults::rebalance_interval")]
    pub rebalance_interval: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WcsphConfig {
    /// Numerical sound speed c_s; default 10 × the initial maximum speed.
    pub sound_speed: Option<f64>,
    /// Accept a Mach number above 0.3.
    #[serde(default)]
    pub force: bool,
    /// δ of the δ-SPH density diffusion (0: off, as in the paper).
    #[serde(default)]
    pub density_diffusion: f64,
    /// ε of Monaghan's artificial stress where the pressure is negative (0: off, as in
    /// the paper).
    #[serde(default)]
    pub artificial_stress: f64,
    /// The discrete pressure gradient ("symmetric", the paper's).
    #[serde(default)]
    pub pressure_gradient: PressureGradientForm,
    /// The initial state ("rest_density", the paper's).
    #[serde(default)]
    pub start: WcsphStart,
}

/// How WCSPH takes the initial state (`wcsph.start`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WcsphStart {
    /// The flow's velocity at the rest density (the paper's).
    #[default]
    RestDensity,
    /// The velocity projected as ISPH's first step does and the density of its pressure
    /// ([`crate::balanced_start`]): no start-up sound wave.
    Balanced,
}

/// A whole case file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    pub name: String,
    pub scheme: SchemeKind,
    #[serde(default = "defaults::dimension")]
    pub dimension: usize,
    pub flow: Flow,
    #[serde(default = "defaults::domain")]
    pub domain: Domain,
    #[serde(default = "defaults::sph")]
    pub sph: Sph,
    #[serde(default = "defaults::time")]
    pub time: Time,
    #[serde(default = "defaults::solver")]
    pub solver: SolverConfig,
    #[serde(default = "defaults::output")]
    pub output: OutputConfig,
    #[serde(default = "defaults::parallel")]
    pub parallel: Parallel,
    #[serde(default = "defaults::wcsph")]
    pub wcsph: WcsphConfig,
}

mod defaults {
    use super::*;
    pub fn swirl() -> f64 {
        0.5
    }
    pub fn half_separation() -> f64 {
        2.0
    }
    pub fn reynolds() -> f64 {
        100.0
    }
    pub fn density() -> f64 {
        1.0
    }
    pub fn axial_velocity() -> f64 {
        1.0
    }
    pub fn radius() -> f64 {
        20.0
    }
    pub fn rings() -> usize {
        126
    }
    pub fn boundary_rows() -> usize {
        3
    }
    pub fn kernel() -> KernelKind {
        KernelKind::Gaussian
    }
    pub fn h_over_dx() -> f64 {
        1.33
    }
    pub fn viscosity() -> ViscosityModel {
        ViscosityModel::Morris
    }
    /// Skillen et al. (2013) recommend 2 of their range 1 to 6.
    pub fn shifting_coefficient() -> f64 {
        2.0
    }
    pub fn end() -> f64 {
        14.0
    }
    pub fn cfl() -> f64 {
        0.125
    }
    pub fn ksp() -> String {
        "cg".into()
    }
    pub fn pc() -> Preconditioner {
        Preconditioner::Icc
    }
    pub fn rtol() -> f64 {
        1e-13
    }
    pub fn atol() -> f64 {
        1e-50
    }
    pub fn max_iterations() -> usize {
        10_000
    }
    pub fn residual_norm() -> ResidualNorm {
        ResidualNorm::Preconditioned
    }
    pub fn pressure_reference() -> PressureReference {
        PressureReference::PinCenter
    }
    pub fn initial_guess() -> InitialGuess {
        InitialGuess::Zero
    }
    pub fn operator() -> Operator {
        Operator::Symmetric
    }
    pub fn reuse_preconditioner_steps() -> usize {
        1
    }
    pub fn preconditioner_support() -> f64 {
        crate::kernel::SUPPORT_IN_H
    }
    pub fn interval() -> f64 {
        1.0
    }
    pub fn rebalance_interval() -> usize {
        10
    }
    pub fn dimension() -> usize {
        2
    }
    pub fn domain() -> Domain {
        Domain {
            radius: radius(),
            rings: rings(),
            boundary_rows: boundary_rows(),
            wall: Wall::default(),
        }
    }
    pub fn sph() -> Sph {
        Sph {
            kernel: kernel(),
            h_over_dx: h_over_dx(),
            viscosity: viscosity(),
            shifting: ShiftingKind::None,
            shifting_coefficient: shifting_coefficient(),
            gradient: SphGradient::Difference,
            density_relaxation: 0.0,
        }
    }
    pub fn time() -> Time {
        Time {
            end: end(),
            cfl: cfl(),
            dt: None,
            max_steps: None,
            viscosity: ViscousStep::Explicit,
            projection: Projection::Standard,
        }
    }
    pub fn solver() -> SolverConfig {
        SolverConfig {
            ksp: ksp(),
            pc: pc(),
            rtol: rtol(),
            atol: atol(),
            max_iterations: max_iterations(),
            residual_norm: residual_norm(),
            pressure_reference: pressure_reference(),
            initial_guess: initial_guess(),
            operator: operator(),
            reuse_preconditioner_steps: reuse_preconditioner_steps(),
            preconditioner_support: preconditioner_support(),
        }
    }
    pub fn output() -> OutputConfig {
        OutputConfig {
            dir: None,
            interval: interval(),
            vorticity_interval: 0.0,
        }
    }
    pub fn parallel() -> Parallel {
        Parallel {
            threads: None,
            rebalance_interval: rebalance_interval(),
        }
    }
    pub fn wcsph() -> WcsphConfig {
        WcsphConfig {
            sound_speed: None,
            force: false,
            density_diffusion: 0.0,
            artificial_stress: 0.0,
            pressure_gradient: PressureGradientForm::Symmetric,
            start: WcsphStart::RestDensity,
        }
    }
}

/// Largest `solver.max_iterations`: PETSc's integer.
const MAX_ITERATIONS_LIMIT: usize = crate::petsc::Index::MAX as usize;

/// Largest `solver.reuse_preconditioner_steps`. The neighbour lists must hold for that
/// many steps, so their radius grows with it (3h + 2.2 (k - 1) CFL h): at k = 16 and
/// CFL 1/8 it is 7.1h, (7.1/3)² ≈ 5.6 times the pairs of 3h.
const MAX_REUSE_STEPS: usize = 16;

/// Largest skin of the ISPH neighbour lists, in units of h: just above that of 16 steps
/// at CFL 1/8 (4.125h, see [`MAX_REUSE_STEPS`]).
const MAX_LIST_SKIN_IN_H: f64 = 4.2;

/// Largest magnitude of a flow or domain size: its square must stay finite.
const MAX_MAGNITUDE: f64 = 1e100;

/// Largest case file read: a case is a page of keys, and a larger file (a snapshot
/// passed by mistake) is refused before it is parsed.
const MAX_CASE_FILE_BYTES: u64 = 1 << 20;

fn invalid(key: &str, value: impl std::fmt::Display, allowed: &str) -> CaseError {
    CaseError::Invalid {
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// One line from a TOML error: its message and, when known, the line number.
fn one_line_toml_error(source: &str, error: &toml::de::Error) -> String {
    let message = error.message().trim().replace('\n', " ");
    match error.span() {
        Some(span) => {
            let line = source[..span.start.min(source.len())].matches('\n').count() + 1;
            format!("{message} (line {line})")
        }
        None => message,
    }
}

/// Sets `table[dotted.key] = value`, creating tables on the way; VALUE is read as TOML
/// (number, bool, string, array) and falls back to a bare string.
fn apply_override(table: &mut toml::Table, text: &str) -> Result<(), CaseError> {
    let fail = |reason: &str| CaseError::Override {
        text: text.into(),
        reason: reason.into(),
    };
    let (key, raw) = text
        .split_once('=')
        .ok_or_else(|| fail("expected KEY=VALUE"))?;
    let key = key.trim();
    let raw = raw.trim();
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut parsed) => parsed.remove("v").unwrap(),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(fail("empty key"));
    }
    let mut current = table;
    for part in &parts[..parts.len() - 1] {
        let entry = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry
            .as_table_mut()
            .ok_or_else(|| fail(&format!("`{part}` is not a table")))?;
    }
    current.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

impl Case {
    /// Reads `path`, applies `overrides` ("a.b=value"), checks types and ranges.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
        let read_error = |source| CaseError::Read {
            path: path.into(),
            source,
        };
        let size = std::fs::metadata(path).map_err(read_error)?.len();
        if size > MAX_CASE_FILE_BYTES {
            return Err(read_error(std::io::Error::other(format!(
                "{size} bytes, more than a case file's {MAX_CASE_FILE_BYTES}"
            ))));
        }
        let source = std::fs::read_to_string(path).map_err(read_error)?;
        Case::from_toml(&source, path, overrides)
    }

    /// As [`Case::load`], from TOML text (`path` only names it in errors).
    pub fn from_toml(source: &str, path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
        let parse_error = |message: String| CaseError::Parse {
            path: path.into(),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(source).map_err(|e| parse_error(one_line_toml_error(source, &e)))?;
        for text in overrides {
            apply_override(&mut table, text)?;
        }
        // Deserialise the file itself when nothing was overridden, so that error spans
        // point at its lines; otherwise the merged table (then no line is given).
        let rendered;
        let text = if overrides.is_empty() {
            source
        } else {
            rendered = toml::to_string(&table).map_err(|e| parse_error(e.to_string()))?;
            &rendered
        };
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|e| parse_error(one_line_toml_error(text, &e)))?;
        let case: Case = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let path = e.path().to_string();
            let mut message = one_line_toml_error(text, e.inner());
            if !overrides.is_empty() {
                if let Some(at) = message.rfind(" (line ") {
                    message.truncate(at);
                }
            }
            let location = if path == "." {
                String::new()
            } else {
                format!("`{path}`: ")
            };
            parse_error(format!("{location}{message}"))
        })?;
        case.validate()?;
        Ok(case)
    }

    /// The initial flow kind, checked.
    pub fn flow_kind(&self) -> FlowKind {
        FlowKind::parse(&self.flow.kind).expect("validated")
    }

    /// Range and consistency checks; the first problem found is returned.
    pub fn validate(&self) -> Result<(), CaseError> {
        let positive = |key: &str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, value, "must be a positive number"))
            }
        };
        if self.name.trim().is_empty() {
            return Err(invalid("name", "\"\"", "must not be empty"));
        }
        if self.name.contains(['/', '\\']) || self.name == ".." || self.name == "." {
            return Err(invalid(
                "name",
                format!("\"{}\"", self.name),
                "must be a plain name, without path separators (it names out/<name>; \
                 output.dir or -o choose another directory)",
            ));
        }
        match self.dimension {
            2 => {}
            3 => {
                return Err(invalid(
                    "dimension",
                    3,
                    "3 needs a 3D particle lattice, which does not exist yet: the ring \
                     lattice and its flows are planar (use 2)",
                ))
            }
            other => {
                return Err(invalid(
                    "dimension",
                    other,
                    "2 (or, once a 3D lattice exists, 3)",
                ))
            }
        }
        if FlowKind::parse(&self.flow.kind).is_none() {
            return Err(invalid(
                "flow.kind",
                format!("\"{}\"", self.flow.kind),
                "one of \"lamb_oseen_dipole\", \"batchelor_dipole\", \"lamb_oseen\", \"batchelor\", \"still\"",
            ));
        }
        if !(self.flow.swirl.is_finite() && self.flow.swirl != 0.0) {
            return Err(invalid(
                "flow.swirl",
                self.flow.swirl,
                "must be finite and nonzero (it sets the viscosity, ν = 2π|swirl|/Re)",
            ));
        }
        positive("flow.half_separation", self.flow.half_separation)?;
        if !self.flow.axial_velocity.is_finite() {
            return Err(invalid(
                "flow.axial_velocity",
                self.flow.axial_velocity,
                "must be a finite number (W of eq. (18))",
            ));
        }
        positive("domain.radius", self.domain.radius)?;
        positive("flow.reynolds", self.flow.reynolds)?;
        positive("flow.density", self.flow.density)?;
        // Squares of these (energies, r²) must stay finite, and ν must be a number.
        for (key, value) in [
            ("flow.swirl", self.flow.swirl),
            ("flow.half_separation", self.flow.half_separation),
            ("flow.axial_velocity", self.flow.axial_velocity),
            ("flow.density", self.flow.density),
            ("domain.radius", self.domain.radius),
        ] {
            if value.abs() > MAX_MAGNITUDE {
                return Err(invalid(key, value, "allowed magnitudes up to 1e100"));
            }
        }
        let nu = self.kinematic_viscosity();
        if !(nu.is_finite() && nu > 0.0) {
            return Err(invalid(
                "flow.reynolds",
                self.flow.reynolds,
                &format!("ν = 2π|swirl|/Re = {nu:e} must be a positive finite number"),
            ));
        }
        if self.domain.rings < 4 {
            return Err(invalid("domain.rings", self.domain.rings, "at least 4"));
        }
        let lattice = self.lattice();
        // Counted ring by ring only for lattices that might fit (nearly π rings² particles).
        let particles = if self.domain.rings <= 100_000 {
            lattice.particle_count()
        } else {
            usize::MAX
        };
        if particles > crate::particles::MAX_SNAPSHOT_PARTICLES {
            return Err(invalid(
                "domain.rings",
                self.domain.rings,
                &format!(
                    "at most {} particles (about π rings²): a snapshot is gathered with \
                     MPI's 32-bit counts",
                    crate::particles::MAX_SNAPSHOT_PARTICLES
                ),
            ));
        }
        if self.domain.boundary_rows == 0 {
            return Err(invalid(
                "domain.boundary_rows",
                0,
                "at least 1 (the rows of fixed particles are the wall)",
            ));
        }
        if self.domain.boundary_rows >= self.domain.rings {
            return Err(invalid(
                "domain.boundary_rows",
                self.domain.boundary_rows,
                &format!("fewer than domain.rings = {}", self.domain.rings),
            ));
        }
        // The vortices lie at ±half_separation with core radius 1 (section IV); the
        // fixed rings, whose velocity is zero, start at the wall radius.
        let wall = lattice.wall_radius();
        if self.flow_kind().is_dipole() && self.flow.half_separation + 1.0 >= wall {
            return Err(invalid(
                "flow.half_separation",
                self.flow.half_separation,
                &format!(
                    "must be less than {:.4}: the fixed rings start at r = {wall:.4}, and each \
                     vortex's core (radius 1) must lie in the fluid",
                    wall - 1.0
                ),
            ));
        }
        if !(self.sph.h_over_dx.is_finite()
            && self.sph.h_over_dx >= 1.0
            && self.sph.h_over_dx <= 4.0)
        {
            return Err(invalid(
                "sph.h_over_dx",
                self.sph.h_over_dx,
                "allowed 1.0 <= h_over_dx <= 4.0",
            ));
        }
        let coefficient = self.sph.shifting_coefficient;
        if !(coefficient.is_finite() && coefficient > 0.0 && coefficient <= 10.0) {
            return Err(invalid(
                "sph.shifting_coefficient",
                coefficient,
                "allowed 0 < shifting_coefficient <= 10 (Skillen et al. use 1 to 6)",
            ));
        }
        positive("time.end", self.time.end)?;
        if !(self.time.cfl > 0.0 && self.time.cfl <= 1.0) {
            return Err(invalid("time.cfl", self.time.cfl, "allowed 0 < cfl <= 1"));
        }
        if let Some(dt) = self.time.dt {
            positive("time.dt", dt)?;
        }
        if self.time.max_steps == Some(0) {
            return Err(invalid("time.max_steps", 0, "at least 1"));
        }
        if self.solver.ksp.trim().is_empty() {
            return Err(invalid(
                "solver.ksp",
                "\"\"",
                "a PETSc KSP type such as \"cg\"",
            ));
        }
        if !(self.solver.rtol > 0.0 && self.solver.rtol < 1.0) {
            return Err(invalid(
                "solver.rtol",
                self.solver.rtol,
                "allowed 0 < rtol < 1",
            ));
        }
        if !(self.solver.atol >= 0.0 && self.solver.atol.is_finite()) {
            return Err(invalid("solver.atol", self.solver.atol, "must be >= 0"));
        }
        if !(1..=MAX_ITERATIONS_LIMIT).contains(&self.solver.max_iterations) {
            return Err(invalid(
                "solver.max_iterations",
                self.solver.max_iterations,
                &format!("allowed 1 <= max_iterations <= {MAX_ITERATIONS_LIMIT}"),
            ));
        }
        if !(1..=MAX_REUSE_STEPS).contains(&self.solver.reuse_preconditioner_steps) {
            return Err(invalid(
                "solver.reuse_preconditioner_steps",
                self.solver.reuse_preconditioner_steps,
                &format!(
                    "allowed 1 <= reuse_preconditioner_steps <= {MAX_REUSE_STEPS} (1: a new \
                     preconditioner every step; the neighbour lists' skin grows with it)"
                ),
            ));
        }
        let skin =
            crate::neighbors::list_skin_in_h(self.solver.reuse_preconditioner_steps, self.time.cfl);
        if self.scheme == SchemeKind::Isph && skin > MAX_LIST_SKIN_IN_H {
            return Err(invalid(
                "solver.reuse_preconditioner_steps",
                self.solver.reuse_preconditioner_steps,
                &format!(
                    "too many for time.cfl = {}: the neighbour lists would need a skin of \
                     {skin:.2}h for them, more than {MAX_LIST_SKIN_IN_H}h (lower either)",
                    self.time.cfl
                ),
            ));
        }
        let support = self.solver.preconditioner_support;
        if !(1.0..=crate::kernel::SUPPORT_IN_H).contains(&support) {
            return Err(invalid(
                "solver.preconditioner_support",
                support,
                "allowed 1 <= preconditioner_support <= 3 (in units of h; 3 is the kernel support)",
            ));
        }
        positive("output.interval", self.output.interval)?;
        let vorticity_interval = self.output.vorticity_interval;
        if !(vorticity_interval.is_finite() && vorticity_interval >= 0.0) {
            return Err(invalid(
                "output.vorticity_interval",
                vorticity_interval,
                "a finite time >= 0 (0: every step)",
            ));
        }
        if self.parallel.threads == Some(0) {
            return Err(invalid("parallel.threads", 0, "at least 1"));
        }
        if self.parallel.rebalance_interval == 0 {
            return Err(invalid("parallel.rebalance_interval", 0, "at least 1"));
        }
        if let Some(c) = self.wcsph.sound_speed {
            positive("wcsph.sound_speed", c)?;
        }
        if self.time.viscosity != ViscousStep::Explicit && self.scheme == SchemeKind::Wcsph {
            return Err(invalid(
                "time.viscosity",
                format!("\"{}\"", self.time.viscosity.name()),
                "\"explicit\" for WCSPH: its sound-speed criterion h/(c_s + v) is far below \
                 the viscous one, so an implicit viscous step would not lengthen its steps \
                 (the implicit step is ISPH's)",
            ));
        }
        if self.sph.gradient != SphGradient::Difference && self.scheme == SchemeKind::Wcsph {
            return Err(invalid(
                "sph.gradient",
                format!("\"{}\"", self.sph.gradient.name()),
                "\"difference\" for WCSPH: the corrected gradient is ISPH's projection's (WCSPH's \
                 pressure force has its own key, wcsph.pressure_gradient)",
            ));
        }
        if self.domain.wall == Wall::FarField {
            if self.time.viscosity != ViscousStep::Explicit {
                return Err(invalid(
                    "time.viscosity",
                    format!("\"{}\"", self.time.viscosity.name()),
                    "\"explicit\" with domain.wall = \"far_field\": the implicit viscous step \
                     takes the dummy particles' velocity as 0",
                ));
            }
            if self.scheme == SchemeKind::Wcsph && self.wcsph.start == WcsphStart::Balanced {
                return Err(invalid(
                    "wcsph.start",
                    "\"balanced\"",
                    "\"rest_density\" with domain.wall = \"far_field\": the balanced start \
                     balances the flow against a resting wall",
                ));
            }
        }
        let relaxation = self.sph.density_relaxation;
        if !(0.0..=1.0).contains(&relaxation) {
            return Err(invalid(
                "sph.density_relaxation",
                relaxation,
                "allowed 0 <= density_relaxation <= 1 (the fraction of the density error one \
                 step removes)",
            ));
        }
        if relaxation != 0.0 && self.scheme == SchemeKind::Wcsph {
            return Err(invalid(
                "sph.density_relaxation",
                relaxation,
                "0 for WCSPH, whose density is a variable of its own (continuity) and whose \
                 pressure already follows the density error through the equation of state",
            ));
        }
        if self.time.projection != Projection::Standard && self.scheme == SchemeKind::Wcsph {
            return Err(invalid(
                "time.projection",
                format!("\"{}\"", self.time.projection.name()),
                "\"standard\" for WCSPH, which has no pressure projection (its pressure comes \
                 from the equation of state)",
            ));
        }
        let delta = self.wcsph.density_diffusion;
        if !(0.0..=1.0).contains(&delta) {
            return Err(invalid(
                "wcsph.density_diffusion",
                delta,
                "allowed 0 <= density_diffusion <= 1 (Molteni and Colagrossi use 0.1)",
            ));
        }
        let epsilon = self.wcsph.artificial_stress;
        if !(0.0..=1.0).contains(&epsilon) {
            return Err(invalid(
                "wcsph.artificial_stress",
                epsilon,
                "allowed 0 <= artificial_stress <= 1 (Monaghan 2000 uses 0.2)",
            ));
        }
        Ok(())
    }

    /// The ring lattice of `[domain]`.
    pub fn lattice(&self) -> RingLattice {
        RingLattice {
            radius: self.domain.radius,
            rings: self.domain.rings,
            boundary_rows: self.domain.boundary_rows,
        }
    }

    /// Kinematic viscosity ν = Γ/Re with Γ = 2πq.
    pub fn kinematic_viscosity(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.flow.swirl.abs() / self.flow.reynolds
    }

    /// Output directory (`output.dir`, default `out/<name>`).
    pub fn output_dir(&self) -> PathBuf {
        self.output
            .dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(&self.name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "name = \"t\"\nscheme = \"isph\"\n[flow]\nkind = \"lamb_oseen_dipole\"\n";

    fn load(text: &str, overrides: &[&str]) -> Result<Case, CaseError> {
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        Case::from_toml(text, Path::new("case.toml"), &overrides)
    }

    #[test]
    fn defaults_are_the_papers() {
        let case = load(MINIMAL, &[]).unwrap();
        assert_eq!(case.domain.rings, 126);
        assert_eq!(case.sph.h_over_dx, 1.33);
        assert_eq!(case.time.cfl, 0.125);
        assert!((case.kinematic_viscosity() - std::f64::consts::PI / 100.0).abs() < 1e-15);
    }

    #[test]
    fn dimension_3_is_refused_until_a_3d_lattice_exists() {
        let three = error_of(MINIMAL, &["dimension=3"]);
        assert!(
            three.contains("`dimension`") && three.contains("3D particle lattice"),
            "{three}"
        );
        let four = error_of(MINIMAL, &["dimension=4"]);
        assert!(four.contains("`dimension`"), "{four}");
        assert_eq!(load(MINIMAL, &["dimension=2"]).unwrap().dimension, 2);
    }

    #[test]
    fn overrides_are_type_checked() {
        let case = load(
            MINIMAL,
            &["domain.rings=60", "time.end=2", "sph.viscosity=takeda"],
        )
        .unwrap();
        assert_eq!((case.domain.rings, case.time.end), (60, 2.0));
        assert_eq!(case.sph.viscosity, ViscosityModel::Takeda);
        let error = error_of(MINIMAL, &["domain.rings=many"]);
        assert!(
            error.contains("`domain.rings`") && error.contains("many"),
            "{error}"
        );
    }

    /// The one-line message of a case that must fail.
    fn error_of(text: &str, overrides: &[&str]) -> String {
        load(text, overrides).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_key() {
        let unknown = error_of(&format!("{MINIMAL}[domain]\nrimgs = 3\n"), &[]);
        assert!(
            unknown.contains("rimgs") && !unknown.contains('\n'),
            "{unknown}"
        );
        let negative = error_of(MINIMAL, &["flow.reynolds=-5"]);
        assert!(
            negative.contains("flow.reynolds") && negative.contains("-5"),
            "{negative}"
        );
        let small_h = error_of(MINIMAL, &["sph.h_over_dx=0.9"]);
        assert!(small_h.contains("sph.h_over_dx"), "{small_h}");
        let malformed = error_of("name = \n", &[]);
        assert!(
            malformed.contains("line 1") && !malformed.contains('\n'),
            "{malformed}"
        );
        let kind = error_of(MINIMAL, &["flow.kind=vortex"]);
        assert!(kind.contains("flow.kind"), "{kind}");
        let form = error_of(MINIMAL, &["wcsph.pressure_gradient=tensile"]);
        assert!(
            form.contains("wcsph.pressure_gradient") && form.contains("tensile_control"),
            "{form}"
        );
        let start = error_of(MINIMAL, &["wcsph.start=projected"]);
        assert!(
            start.contains("wcsph.start") && start.contains("balanced"),
            "{start}"
        );
        let tic = load(MINIMAL, &["wcsph.pressure_gradient=tensile_control"]).unwrap();
        assert_eq!(
            tic.wcsph.pressure_gradient,
            PressureGradientForm::TensileControl
        );
        for support in ["0.5", "3.5"] {
            let set = format!("solver.preconditioner_support={support}");
            let error = error_of(MINIMAL, &[&set]);
            assert!(
                error.contains("solver.preconditioner_support") && error.contains(support),
                "{error}"
            );
        }
        assert!(load(MINIMAL, &["solver.preconditioner_support=2"]).is_ok());
    }

    #[test]
    fn values_without_a_meaning_are_refused_by_key() {
        for (set, key) in [
            ("flow.swirl=0", "flow.swirl"),
            ("domain.boundary_rows=0", "domain.boundary_rows"),
            ("flow.half_separation=25", "flow.half_separation"),
            // The fixed rings start at 19.68, so a core of radius 1 at 19 reaches them.
            ("flow.half_separation=19", "flow.half_separation"),
            ("domain.rings=7000", "domain.rings"),
            (
                "solver.reuse_preconditioner_steps=17",
                "solver.reuse_preconditioner_steps",
            ),
            ("solver.max_iterations=0", "solver.max_iterations"),
            ("solver.max_iterations=3000000000", "solver.max_iterations"),
            ("name=\"../elsewhere\"", "name"),
            ("wcsph.density_diffusion=-0.1", "wcsph.density_diffusion"),
            ("wcsph.artificial_stress=2", "wcsph.artificial_stress"),
            ("sph.density_relaxation=1.5", "sph.density_relaxation"),
            ("sph.density_relaxation=-0.1", "sph.density_relaxation"),
            (
                "output.vorticity_interval=-0.01",
                "output.vorticity_interval",
            ),
        ] {
            let error = error_of(MINIMAL, &[set]);
            assert!(error.contains(&format!("`{key}`")), "{set}: {error}");
        }
        for fine in [
            "flow.swirl=-0.5",
            "solver.reuse_preconditioner_steps=16",
            "flow.half_separation=18.5",
            "output.vorticity_interval=0.01",
        ] {
            assert!(load(MINIMAL, &[fine]).is_ok(), "{fine}");
        }
        // The lists' skin for 16 steps at CFL 1/2: 2 · 1.1 · 15 · 0.5 = 16.5h.
        let skin = error_of(
            MINIMAL,
            &["solver.reuse_preconditioner_steps=16", "time.cfl=0.5"],
        );
        assert!(
            skin.contains("`solver.reuse_preconditioner_steps`") && skin.contains("16.50h"),
            "{skin}"
        );
        // One vortex at the origin has no use for half_separation.
        assert!(load(MINIMAL, &["flow.kind=lamb_oseen", "domain.radius=1.5"]).is_ok());
    }

    #[test]
    fn the_far_field_wall_refuses_the_steps_that_take_the_wall_at_rest() {
        let far = "domain.wall=far_field";
        assert_eq!(load(MINIMAL, &[far]).unwrap().domain.wall, Wall::FarField);
        assert_eq!(load(MINIMAL, &[]).unwrap().domain.wall, Wall::Resting);
        let implicit = error_of(MINIMAL, &[far, "time.viscosity=implicit"]);
        assert!(
            implicit.contains("`time.viscosity`") && implicit.contains("far_field"),
            "{implicit}"
        );
        let balanced = error_of(MINIMAL, &[far, "scheme=wcsph", "wcsph.start=balanced"]);
        assert!(
            balanced.contains("`wcsph.start`") && balanced.contains("far_field"),
            "{balanced}"
        );
        assert!(load(MINIMAL, &[far, "scheme=wcsph"]).is_ok());
        assert!(error_of(MINIMAL, &["domain.wall=open"]).contains("domain.wall"));
    }
}
