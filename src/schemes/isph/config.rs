//! ISPH's own configuration, the `[isph]` table of a case: the projection, its
//! gradient, the density-invariance source, the viscous step, and its two solvers
//! (`[isph.pressure_solver]`, options prefix `-pressure_`; `[isph.viscous_solver]`,
//! `-viscous_`). Each value's range is checked here, and so is what ISPH refuses of the
//! rest of the case ([`IsphConfig::check_boundary`]). WCSPH's balanced start solves
//! pressure Poisson equations too, with a [`PressureSolverConfig`] of its own.
use crate::boundary::Boundary;
use crate::physics::neighbors::list_skin_in_h;
use crate::physics::InvalidValue;
use serde::{Deserialize, Serialize};

/// `[isph]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IsphConfig {
    /// What the pressure Poisson equation solves for.
    #[serde(default)]
    pub projection: Projection,
    /// The SPH divergence and pressure gradient of the projection.
    #[serde(default)]
    pub gradient: ProjectionGradient,
    /// γ of the density-invariance source (a property of the particles' spacing, so a
    /// resumed run keeps it): the fraction of each particle's kernel-sum density error
    /// (against its own initial value) the projection removes in one step, as a
    /// divergence γ(1 − Cₐ/Cₐ⁰)/Δt added to that of v* (0: the paper's divergence-free
    /// projection).
    #[serde(default)]
    pub density_relaxation: f64,
    /// How the intermediate velocity takes the viscous term.
    #[serde(default)]
    pub viscous_step: ViscousStep,
    /// How the step advances the velocities and positions in time.
    #[serde(default)]
    pub time_integration: TimeIntegration,
    #[serde(default)]
    pub pressure_solver: PressureSolverConfig,
    #[serde(default)]
    pub viscous_solver: ViscousSolverConfig,
}

/// `isph.projection`: what the ISPH pressure Poisson equation solves for.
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
    /// ([`crate::physics::operators::shepard_average`]): the increment's equation
    /// restores what the filter takes from the smooth part, and the modes the SPH
    /// gradient cannot see no longer pile up over the steps.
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

/// `isph.gradient`: the divergence and pressure gradient of ISPH's projection.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProjectionGradient {
    /// Σᵦ Vᵦ (fᵦ − fₐ) ∇ₐWₐᵦ (the paper's): exact for a linear field only where the
    /// particles are ordered.
    #[default]
    Difference,
    /// The difference form times the inverse of the same sum of the positions (Bonet
    /// and Lok 1999, [`crate::physics::operators::correction_inverses`]): exact for
    /// every linear field on any particle arrangement.
    Corrected,
}

impl ProjectionGradient {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            ProjectionGradient::Difference => "difference",
            ProjectionGradient::Corrected => "corrected",
        }
    }
}

/// `isph.time_integration`: how the projection and the positions advance in time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeIntegration {
    /// The paper's: vⁿ⁺¹ divergence-free at xⁿ, xⁿ⁺¹ = xⁿ + Δt (vⁿ + vⁿ⁺¹)/2. The velocity
    /// turns with the flow only by the projection, which each step puts it on the
    /// divergence-free fields of the step's start: a particle circling at Ω keeps
    /// cos(ΩΔt) of its speed per step, a loss of about Ω²Δt of the energy per unit time
    /// (first order), whatever the spatial operators.
    #[default]
    FirstOrder,
    /// Staggered in time, as leapfrog (Störmer-Verlet) is for constrained mechanics
    /// (SHAKE; Hairer, Lubich and Wanner, "Geometric Numerical Integration", Springer
    /// 2006, ch. VII.1): the velocities live at the half steps, the projection makes
    /// their mean about tᵏ, (v* + vᵏ⁺¹ᐟ²)/2, divergence-free at xᵏ (a Poisson equation
    /// with twice the divergence of v*), and xᵏ⁺¹ = xᵏ + Δt vᵏ⁺¹ᐟ². The projection then
    /// reflects the velocity about the divergence-free fields instead of projecting it,
    /// which keeps its length: a circling particle turns by ΩΔt a step at its speed
    /// (second order for the inviscid motion; the viscous term stays explicit Euler).
    /// The run starts by projecting v⁰ onto the discretely divergence-free fields (the
    /// reflection would keep its divergence) and with half a step's kick of the initial
    /// field's pressure (∇²p = −ρ ∂ᵢvⱼ ∂ⱼvᵢ). Only with the difference-form operators,
    /// whose divergence of the gradient stays below eq. (9)'s Laplacian: a mode where it
    /// exceeds it grows under the reflection.
    Leapfrog,
}

impl TimeIntegration {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            TimeIntegration::FirstOrder => "first_order",
            TimeIntegration::Leapfrog => "leapfrog",
        }
    }

    /// The factor on the divergence of v* in the pressure Poisson equation: 1 to make
    /// vⁿ⁺¹ divergence-free, 2 to make the mean of v* and vᵏ⁺¹ᐟ² so.
    pub fn divergence_factor(self) -> f64 {
        match self {
            TimeIntegration::FirstOrder => 1.0,
            TimeIntegration::Leapfrog => 2.0,
        }
    }
}

/// The refusal of `isph.time_integration = "leapfrog"` together with `other` (a key and
/// its value), and why.
fn leapfrog_refused(other: String, why: &str) -> InvalidValue {
    InvalidValue::new(
        "isph.time_integration",
        "\"leapfrog\"",
        format!("\"first_order\" with {other}: {why}"),
    )
}

/// `isph.viscous_step`: how the intermediate velocity takes the viscous term.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViscousStep {
    /// v* = vⁿ + Δt Π(vⁿ), under the viscous criterion Δt ≤ CFL h²/ν.
    #[default]
    Explicit,
    /// (I - Δt Π) v* = vⁿ (backward Euler), solved with its own PETSc KSP
    /// (`[isph.viscous_solver]`, options prefix `-viscous_`); no viscous criterion.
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

/// Preconditioner choice (`pc` of a pressure solver).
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

impl Preconditioner {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            Preconditioner::None => "none",
            Preconditioner::Jacobi => "jacobi",
            Preconditioner::Icc => "icc",
            Preconditioner::Gamg => "gamg",
            Preconditioner::Hypre => "hypre",
        }
    }
}

/// How the pressure's additive constant is fixed (`pressure_reference`).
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

/// Which residual norm `rtol` is measured in (KSPSetNormType).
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

/// A pressure Poisson solver: `[isph.pressure_solver]`, and WCSPH's
/// `[wcsph.balanced_start_solver]`. The defaults are the paper's CG at rtol 1e-13, with
/// ICC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureSolverConfig {
    #[serde(default = "PressureSolverConfig::default_ksp")]
    pub ksp: String,
    #[serde(default = "PressureSolverConfig::default_pc")]
    pub pc: Preconditioner,
    #[serde(default = "PressureSolverConfig::default_rtol")]
    pub rtol: f64,
    #[serde(default = "PressureSolverConfig::default_atol")]
    pub atol: f64,
    #[serde(default = "PressureSolverConfig::default_max_iterations")]
    pub max_iterations: usize,
    /// The norm `rtol` applies to.
    #[serde(default = "PressureSolverConfig::default_residual_norm")]
    pub residual_norm: ResidualNorm,
    #[serde(default = "PressureSolverConfig::default_pressure_reference")]
    pub pressure_reference: PressureReference,
    #[serde(default = "PressureSolverConfig::default_initial_guess")]
    pub initial_guess: InitialGuess,
    #[serde(default = "PressureSolverConfig::default_operator")]
    pub operator: Operator,
    /// Build the preconditioner at most every this many steps and reuse it in between
    /// (KSPSetReusePreconditioner); 1 builds it every step.
    #[serde(default = "PressureSolverConfig::default_reuse_preconditioner_steps")]
    pub reuse_preconditioner_steps: usize,
    /// Radius, in units of h, of the pairs kept in the matrix the preconditioner is built
    /// from: the eq. (9) Laplacian over pairs closer than this (so still with zero row
    /// sums). CG always multiplies by the whole matrix, so the solution is the same to
    /// the tolerance; only the preconditioner changes. At the kernel's support (the
    /// default when absent: 3 for the Gaussian, 2 for the Wendland kernels) the
    /// preconditioner is built from A itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preconditioner_support: Option<f64>,
}

impl Default for PressureSolverConfig {
    fn default() -> Self {
        PressureSolverConfig {
            ksp: Self::default_ksp(),
            pc: Self::default_pc(),
            rtol: Self::default_rtol(),
            atol: Self::default_atol(),
            max_iterations: Self::default_max_iterations(),
            residual_norm: Self::default_residual_norm(),
            pressure_reference: Self::default_pressure_reference(),
            initial_guess: Self::default_initial_guess(),
            operator: Self::default_operator(),
            reuse_preconditioner_steps: Self::default_reuse_preconditioner_steps(),
            preconditioner_support: None,
        }
    }
}

/// Largest `max_iterations` of a solver: PETSc's integer.
const MAX_ITERATIONS_LIMIT: usize = crate::petsc::Index::MAX as usize;

/// Largest `reuse_preconditioner_steps`. The neighbour lists must hold for that many
/// steps, so their radius grows with it (3h + 2.2 (k - 1) CFL h): at k = 16 and CFL 1/8
/// it is 7.1h, (7.1/3)² ≈ 5.6 times the pairs of 3h.
const MAX_REUSE_STEPS: usize = 16;

/// Largest skin of the ISPH neighbour lists, in units of h: just above that of 16 steps
/// at CFL 1/8 (4.125h, see [`MAX_REUSE_STEPS`]).
const MAX_LIST_SKIN_IN_H: f64 = 4.2;

/// The smallest relative tolerance a solve can be asked for: below the round-off of a
/// sum of ~50 terms per row in f64, no residual can be measured.
const SMALLEST_RTOL: f64 = 1e-16;

impl PressureSolverConfig {
    fn default_ksp() -> String {
        "cg".into()
    }
    fn default_pc() -> Preconditioner {
        Preconditioner::Icc
    }
    fn default_rtol() -> f64 {
        1e-13
    }
    fn default_atol() -> f64 {
        1e-50
    }
    fn default_max_iterations() -> usize {
        10_000
    }
    fn default_residual_norm() -> ResidualNorm {
        ResidualNorm::Preconditioned
    }
    fn default_pressure_reference() -> PressureReference {
        PressureReference::PinCenter
    }
    fn default_initial_guess() -> InitialGuess {
        InitialGuess::Zero
    }
    fn default_operator() -> Operator {
        Operator::Symmetric
    }
    fn default_reuse_preconditioner_steps() -> usize {
        1
    }

    /// The radius of the pairs the preconditioner is built from, in units of h, for a
    /// kernel whose support is `support_in_h` h: `preconditioner_support`, or the support.
    pub fn preconditioner_support_in_h(&self, support_in_h: f64) -> f64 {
        self.preconditioner_support.unwrap_or(support_in_h)
    }

    /// The ranges of the table at `table` (its key in the case file), for a kernel whose
    /// support is `support_in_h` h.
    pub fn check(&self, table: &str, support_in_h: f64) -> Result<(), InvalidValue> {
        let key = |name: &str| format!("{table}.{name}");
        if self.ksp.trim().is_empty() {
            return Err(InvalidValue::new(
                &key("ksp"),
                "\"\"",
                "a PETSc KSP type such as \"cg\"",
            ));
        }
        if !(SMALLEST_RTOL..1.0).contains(&self.rtol) {
            return Err(InvalidValue::new(
                &key("rtol"),
                self.rtol,
                format!(
                    "allowed {SMALLEST_RTOL:e} <= rtol < 1: the residual's reduction the solve \
                     reaches (below 1e-16 it cannot be measured in f64)"
                ),
            ));
        }
        if !(self.atol >= 0.0 && self.atol.is_finite()) {
            return Err(InvalidValue::new(&key("atol"), self.atol, "must be >= 0"));
        }
        check_iterations(&key("max_iterations"), self.max_iterations)?;
        if !(1..=MAX_REUSE_STEPS).contains(&self.reuse_preconditioner_steps) {
            return Err(InvalidValue::new(
                &key("reuse_preconditioner_steps"),
                self.reuse_preconditioner_steps,
                format!(
                    "allowed 1 <= reuse_preconditioner_steps <= {MAX_REUSE_STEPS} (1: a new \
                     preconditioner every step; the neighbour lists' skin grows with it)"
                ),
            ));
        }
        let support = self.preconditioner_support_in_h(support_in_h);
        if !(1.0..=support_in_h).contains(&support) {
            return Err(InvalidValue::new(
                &key("preconditioner_support"),
                support,
                format!(
                    "allowed 1 <= preconditioner_support <= {support_in_h} (in units of h; \
                     {support_in_h} is the kernel support)"
                ),
            ));
        }
        Ok(())
    }
}

fn check_iterations(key: &str, iterations: usize) -> Result<(), InvalidValue> {
    if (1..=MAX_ITERATIONS_LIMIT).contains(&iterations) {
        return Ok(());
    }
    Err(InvalidValue::new(
        key,
        iterations,
        format!("allowed 1 <= max_iterations <= {MAX_ITERATIONS_LIMIT}"),
    ))
}

/// The implicit viscous step's solver (`[isph.viscous_solver]`, options prefix
/// `-viscous_`). The matrix is Vₐ(I − Δt Π), strongly diagonally dominant at the steps
/// the other criteria allow (Δt ν/h² of order 1), so a few Jacobi-preconditioned CG
/// iterations from vⁿ reach the tolerance; rtol 1e-10 on ‖b − A x‖ puts the solve's
/// error far below the step's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViscousSolverConfig {
    #[serde(default = "ViscousSolverConfig::default_ksp")]
    pub ksp: String,
    /// A PETSc PC type ("jacobi", "none", "bjacobi", ...).
    #[serde(default = "ViscousSolverConfig::default_pc")]
    pub pc: String,
    /// On ‖b − A x‖.
    #[serde(default = "ViscousSolverConfig::default_rtol")]
    pub rtol: f64,
    #[serde(default = "ViscousSolverConfig::default_max_iterations")]
    pub max_iterations: usize,
}

impl Default for ViscousSolverConfig {
    fn default() -> Self {
        ViscousSolverConfig {
            ksp: Self::default_ksp(),
            pc: Self::default_pc(),
            rtol: Self::default_rtol(),
            max_iterations: Self::default_max_iterations(),
        }
    }
}

impl ViscousSolverConfig {
    fn default_ksp() -> String {
        "cg".into()
    }
    fn default_pc() -> String {
        "jacobi".into()
    }
    fn default_rtol() -> f64 {
        1e-10
    }
    fn default_max_iterations() -> usize {
        1000
    }

    pub fn check(&self) -> Result<(), InvalidValue> {
        for (name, value) in [("ksp", &self.ksp), ("pc", &self.pc)] {
            if value.trim().is_empty() {
                return Err(InvalidValue::new(
                    &format!("isph.viscous_solver.{name}"),
                    "\"\"",
                    format!("a PETSc {} type", name.to_uppercase()),
                ));
            }
        }
        if !(SMALLEST_RTOL..1.0).contains(&self.rtol) {
            return Err(InvalidValue::new(
                "isph.viscous_solver.rtol",
                self.rtol,
                format!("allowed {SMALLEST_RTOL:e} <= rtol < 1"),
            ));
        }
        check_iterations("isph.viscous_solver.max_iterations", self.max_iterations)
    }
}

impl IsphConfig {
    /// The ranges of `[isph]`, for a kernel whose support is `support_in_h` h.
    pub fn check(&self, support_in_h: f64) -> Result<(), InvalidValue> {
        let relaxation = self.density_relaxation;
        if !(0.0..=1.0).contains(&relaxation) {
            return Err(InvalidValue::new(
                "isph.density_relaxation",
                relaxation,
                "allowed 0 <= density_relaxation <= 1 (the fraction of the density error one \
                 step removes)",
            ));
        }
        let leapfrog = self.time_integration == TimeIntegration::Leapfrog;
        if leapfrog && self.projection.is_incremental() {
            return Err(leapfrog_refused(
                format!("isph.projection = \"{}\"", self.projection.name()),
                "the leapfrog step solves for the pressure itself (isph.projection = \
                 \"standard\")",
            ));
        }
        if leapfrog && self.gradient != ProjectionGradient::Difference {
            return Err(leapfrog_refused(
                format!("isph.gradient = \"{}\"", self.gradient.name()),
                "on disordered particles the divergence of the corrected gradient exceeds \
                 eq. (9)'s Laplacian for some modes, and the leapfrog's reflection amplifies \
                 them (the Re = 5000 dipole at nr = 126 blows up at t = 11; the difference \
                 form's stays below it)",
            ));
        }
        self.pressure_solver
            .check("isph.pressure_solver", support_in_h)?;
        self.viscous_solver.check()
    }

    /// The neighbour lists' skin that the steps a preconditioner serves ask for at `cfl`
    /// must stay within reach.
    pub fn check_list_skin(&self, cfl: f64) -> Result<(), InvalidValue> {
        let reuse = self.pressure_solver.reuse_preconditioner_steps;
        let skin = list_skin_in_h(reuse, cfl);
        if skin > MAX_LIST_SKIN_IN_H {
            return Err(InvalidValue::new(
                "isph.pressure_solver.reuse_preconditioner_steps",
                reuse,
                format!(
                    "too many for time.cfl = {cfl}: the neighbour lists would need a skin of \
                     {skin:.2}h for them, more than {MAX_LIST_SKIN_IN_H}h (lower either)"
                ),
            ));
        }
        Ok(())
    }

    /// What ISPH refuses of a boundary: the implicit viscous step eliminates the dummy
    /// particles as v = 0, so their boundary must keep them at rest; the leapfrog's
    /// reflection carries a divergence from step to step with its sign changed, so a
    /// boundary that sets its particles' velocity each step (putting a divergence at
    /// the wall each step) sets the energy oscillating.
    pub fn check_boundary<const D: usize>(
        &self,
        boundary: &dyn Boundary<D>,
    ) -> Result<(), InvalidValue> {
        if self.viscous_step != ViscousStep::Explicit && !boundary.particles_rest() {
            return Err(InvalidValue::new(
                "isph.viscous_step",
                format!("\"{}\"", self.viscous_step.name()),
                format!(
                    "\"explicit\" with domain.wall = \"{}\": the implicit viscous step takes \
                     the dummy particles' velocity as 0",
                    boundary.name()
                ),
            ));
        }
        if self.time_integration == TimeIntegration::Leapfrog && !boundary.particles_rest() {
            return Err(leapfrog_refused(
                format!("domain.wall = \"{}\"", boundary.name()),
                "the wall sets its dummy particles' velocity each step, and the leapfrog's \
                 reflection carries the divergence that puts at the wall into the next step \
                 (the energy oscillates by 2-4% between steps)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::{far_field::FarFieldWall, resting::RestingWall};
    use crate::physics::lattice::RingLattice;

    #[test]
    fn the_implicit_step_asks_the_boundary_whether_its_particles_rest() {
        let implicit = IsphConfig {
            viscous_step: ViscousStep::CrankNicolson,
            ..IsphConfig::default()
        };
        let far = FarFieldWall::around(&RingLattice::default(), 1.0);
        let error = implicit.check_boundary::<2>(&far).unwrap_err().to_string();
        assert!(
            error.contains("`isph.viscous_step`")
                && error.contains("\"crank_nicolson\"")
                && error.contains("domain.wall = \"far_field\""),
            "{error}"
        );
        assert!(implicit.check_boundary::<2>(&RestingWall).is_ok());
        assert!(IsphConfig::default().check_boundary::<2>(&far).is_ok());
    }

    #[test]
    fn ranges_name_the_key() {
        let support = 3.0;
        let mut config = IsphConfig::default();
        assert!(config.check(support).is_ok() && config.check_list_skin(0.125).is_ok());
        config.pressure_solver.rtol = 1e-320;
        let error = config.check(support).unwrap_err().to_string();
        assert!(error.contains("`isph.pressure_solver.rtol`"), "{error}");
        let mut config = IsphConfig::default();
        config.pressure_solver.reuse_preconditioner_steps = 16;
        // The lists' skin for 16 steps at CFL 1/2: 2 · 1.1 · 15 · 0.5 = 16.5h.
        let error = config.check_list_skin(0.5).unwrap_err().to_string();
        assert!(
            error.contains("`isph.pressure_solver.reuse_preconditioner_steps`")
                && error.contains("16.50h"),
            "{error}"
        );
        let mut config = IsphConfig::default();
        config.viscous_solver.rtol = 0.0;
        let error = config.check(support).unwrap_err().to_string();
        assert!(error.contains("`isph.viscous_solver.rtol`"), "{error}");
    }
}
