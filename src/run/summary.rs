//! `summary.json`: the totals of a run, however it ended, and the seconds of each phase.
use serde::Serialize;
use std::path::Path;

/// Seconds spent per phase, summed over the run (rank 0's clock).
#[derive(Debug, Clone, Default, Serialize)]
pub struct PhaseSeconds {
    /// Migration, reordering, halo exchange.
    pub decomposition: f64,
    pub neighbors: f64,
    /// PPE matrix assembly (ISPH).
    pub assembly: f64,
    /// PC set-up (ISPH).
    pub preconditioner_setup: f64,
    /// KSP iterations (ISPH).
    pub ksp_solve: f64,
    /// The ISPH viscous stage: the explicit sum, or the implicit step's assembly and
    /// KSP solves (`isph.viscous_step`).
    pub viscous: f64,
    /// The SPH vorticity and its measures (`output.vorticity_interval`).
    pub vorticity: f64,
    /// Output and the other diagnostics.
    pub output: f64,
    /// Everything else: SPH sums, integration.
    pub rest: f64,
}

impl PhaseSeconds {
    /// The seconds of each phase spent since `earlier` (the same clock read before), as
    /// `phase value` pairs for a log line.
    pub fn since(&self, earlier: &PhaseSeconds) -> String {
        let phases = [
            ("decomposition", self.decomposition - earlier.decomposition),
            ("neighbors", self.neighbors - earlier.neighbors),
            ("assembly", self.assembly - earlier.assembly),
            (
                "preconditioner_setup",
                self.preconditioner_setup - earlier.preconditioner_setup,
            ),
            ("ksp_solve", self.ksp_solve - earlier.ksp_solve),
            ("viscous", self.viscous - earlier.viscous),
            ("vorticity", self.vorticity - earlier.vorticity),
            ("output", self.output - earlier.output),
            ("rest", self.rest - earlier.rest),
        ];
        phases
            .iter()
            .map(|(name, seconds)| format!("{name} {seconds:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Contents of `summary.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    pub case: String,
    pub scheme: String,
    pub viscosity: String,
    pub particles: usize,
    pub boundary_particles: usize,
    pub ranks: usize,
    pub threads_per_rank: usize,
    pub steps: usize,
    pub final_time: f64,
    pub snapshots: usize,
    /// Wall seconds of this invocation (from its last resume, if any).
    pub wall_seconds: f64,
    pub particle_steps_per_second: f64,
    /// Snapshot time and step this invocation resumed from (`--resume`).
    pub resumed_from_time: Option<f64>,
    pub resumed_from_step: Option<usize>,
    /// Wall seconds of the whole run: this invocation plus the parts it resumed.
    pub run_wall_seconds: f64,
    pub seconds: PhaseSeconds,
    /// The scheme's own entries ([`crate::schemes::Scheme::summary`]: ISPH's solver
    /// statistics), at the top level of the JSON.
    #[serde(flatten)]
    pub scheme_summary: serde_json::Map<String, serde_json::Value>,
    /// Rebuilds of the halo and neighbour lists (fewer than `steps` with a skin).
    pub neighbor_list_builds: usize,
    /// The first output interval over which the kinetic energy rose by more than
    /// [`crate::run::diagnostics::ENERGY_GAIN_TOLERANCE`] (null if none did).
    pub energy_gain: Option<crate::run::diagnostics::EnergyGain>,
    /// The kinetic energy lost by the end, viscosity's share and the scheme's own
    /// ([`crate::run::diagnostics::EnergyBudget`]).
    pub energy_budget: Option<crate::run::diagnostics::EnergyBudget>,
    /// The first snapshot's budget at which the scheme's own loss exceeded
    /// [`crate::run::diagnostics::OWN_DISSIPATION_FACTOR`] times the viscous one (null
    /// if it never did).
    pub own_dissipation: Option<crate::run::diagnostics::EnergyBudget>,
    /// The first time at which a step's viscous term added kinetic energy (null if none
    /// did): the discrete viscous operator had stopped being dissipative.
    pub viscous_gain_time: Option<f64>,
    pub petsc_version: String,
    pub h: f64,
    pub spacing: f64,
    pub nu: f64,
    /// The run reached its end time (or step limit).
    pub completed: bool,
    /// The run stopped early on SIGUSR1, after a snapshot it can be resumed from.
    pub stopped_on_request: bool,
    pub error: Option<String>,
}

impl Summary {
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text + "\n")
    }
}
