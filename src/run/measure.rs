//! The measure stage of the time loop: what a diagnostics line says of the flow, when
//! the vorticity is measured (and the energy budget between its measurements), and the
//! line itself.
use crate::io::DiagnosticsRow;
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::NeighborList;
use crate::physics::operators;
use crate::physics::particles::Particles;
use crate::run::diagnostics::{
    vorticity_diagnostics, ExactErrors, FlowDiagnostics, VorticityDiagnostics,
};
use crate::schemes::StepReport;
use mpi::topology::SimpleCommunicator;

/// What a diagnostics line says of the flow: the instant's measures and, when the
/// vorticity was measured at it, the vorticity's measures and the energy budget since the
/// last such line.
pub struct Measures {
    pub flow: FlowDiagnostics,
    pub vorticity: Option<(VorticityDiagnostics, Budget)>,
    /// The errors against the exact solution, for a flow with one.
    pub exact: Option<ExactErrors>,
}

/// The energy budget between two vorticity measurements (one step apart when it is
/// measured every step).
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// -dE/dt over the interval, measured: (E then - E now)/(t now - t then) (NaN at the
    /// start).
    pub dissipation: f64,
    /// What viscosity removes: 2ν × the interval's mean enstrophy (trapezoidal).
    pub viscous_dissipation: f64,
}

/// When the vorticity is measured (an SPH sum over the pairs, with the gradient
/// correction: for WCSPH it costs about half as much as the step itself): at every step
/// when `interval` is 0, else at the first step at or past each multiple of `interval`;
/// and always at a snapshot, a stop and the end. Between measurements the vorticity
/// columns of `diagnostics.csv` are `nan`.
pub struct VorticityClock {
    interval: f64,
    /// Time of the last measurement and the simulated time since (summed from the
    /// steps' Δt, so that measured every step the budget divides by the step's own Δt),
    /// and its energy and enstrophy.
    last_time: f64,
    span: f64,
    last_energy: f64,
    last_enstrophy: f64,
    /// 2ν∫Z dt from t = 0 to the last measurement.
    viscous_loss: f64,
}

impl VorticityClock {
    /// The last measurement at `since` (of `energy` and `enstrophy`, viscosity having
    /// taken `viscous_loss` by then), the clock at `now`.
    pub fn new(
        interval: f64,
        (since, now): (f64, f64),
        (energy, enstrophy): (f64, f64),
        viscous_loss: f64,
    ) -> Self {
        Self {
            interval,
            last_time: since,
            span: now - since,
            last_energy: energy,
            last_enstrophy: enstrophy,
            viscous_loss,
        }
    }

    /// 2ν∫Z dt from t = 0 to the last measurement.
    pub fn viscous_loss(&self) -> f64 {
        self.viscous_loss
    }

    /// Whether a measurement falls due at `time`, a step of `dt` after the last one.
    pub fn advance(&mut self, time: f64, dt: f64) -> bool {
        self.span += dt;
        // A relative slack so that a step landing on a multiple to rounding counts.
        let slot = |t: f64| (t / self.interval * (1.0 + 1e-12) + 1e-9).floor();
        // (An interval so small that t / interval overflows means every step.)
        self.interval == 0.0 || !slot(time).is_finite() || slot(time) > slot(self.last_time)
    }

    /// The budget since the last measurement, which `time`'s becomes.
    pub fn measured(&mut self, time: f64, energy: f64, enstrophy: f64, nu: f64) -> Budget {
        let budget = Budget {
            dissipation: (self.last_energy - energy) / self.span,
            viscous_dissipation: nu * (self.last_enstrophy + enstrophy),
        };
        let viscous_loss = self.viscous_loss + budget.viscous_dissipation * self.span;
        *self = Self::new(
            self.interval,
            (time, time),
            (energy, enstrophy),
            viscous_loss,
        );
        budget
    }
}

/// The vorticity columns of a line between measurements.
pub const UNMEASURED: (VorticityDiagnostics, Budget) = (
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

/// The diagnostics line of a step (the initial line: step 0 with the default report).
pub fn row(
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
        pressure_stage_dissipation: report
            .stage_dissipation
            .map_or(f64::NAN, |stages| stages.pressure),
        max_axial_velocity: flow.max_axial_velocity,
        axial_flux: flow.axial_momentum / rest_density,
        max_shift: report.max_shift,
        velocity_linf_error: measures.exact.map_or(f64::NAN, |e| e.linf),
        velocity_l1_error: measures.exact.map_or(f64::NAN, |e| e.l1),
        exact_kinetic_energy: measures.exact.map_or(f64::NAN, |e| e.kinetic_energy),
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

/// The vorticity of the current velocities on `neighbors`, into the particles'
/// `vorticity`, and its measures over the disc of `region` (collective).
pub fn measure_vorticity<const D: usize>(
    comm: &SimpleCommunicator,
    kernel: &Kernel<D>,
    particles: &mut Particles<D>,
    neighbors: &NeighborList,
    region: f64,
) -> VorticityDiagnostics {
    let omega = operators::vorticity(particles, neighbors, kernel);
    let owned = particles.owned();
    particles.vorticity[..owned].copy_from_slice(&omega[..owned]);
    vorticity_diagnostics(comm, particles, region)
}
