//! One rank's SPH physics, with no MPI and no files: the kernel, the particle lattice
//! and fields, neighbour lists, the SPH operators (eq. (9) among them), the viscosity
//! models of eqs. (10), (11) and (13), particle shifting, the Tait equation of state and
//! the initial flows with their exact solutions. Each piece defines its own parameter
//! types, from which the case schema is built ([`crate::case`]).
//!
//! Imports nothing else of the crate.
pub mod equation_of_state;
pub mod flows;
pub mod kernel;
pub mod lattice;
pub mod neighbors;
pub mod operators;
pub mod particles;
pub mod periodic;
pub mod shifting;
pub mod viscosity;

/// A parameter outside what it means: its case-file key, the value, and what is allowed.
/// Every parameter type checks its own values and says so with one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid value for `{key}`: {value} ({allowed})")]
pub struct InvalidValue {
    pub key: String,
    pub value: String,
    pub allowed: String,
}

impl InvalidValue {
    pub fn new(key: &str, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        InvalidValue {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// `value` within `low..=high` (so finite), else an error naming the range and what the
/// value is (`meaning`).
pub fn within(
    key: &str,
    value: f64,
    low: f64,
    high: f64,
    meaning: &str,
) -> Result<(), InvalidValue> {
    if (low..=high).contains(&value) {
        return Ok(());
    }
    let name = key.rsplit('.').next().unwrap_or(key);
    Err(InvalidValue::new(
        key,
        short(value),
        format!(
            "allowed {} <= {name} <= {}: {meaning}",
            short(low),
            short(high)
        ),
    ))
}

/// A number as people write it: 0.5, 10, 1e-6, 1e9 (NaN and inf as Rust prints them).
fn short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-3..1e4).contains(&x.abs()) {
        x.to_string()
    } else {
        format!("{x:e}")
    }
}

/// The SPH discretisation both schemes share (`[sph]`): the kernel and its width, the
/// viscous term, and particle shifting.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sph {
    #[serde(default)]
    pub kernel: kernel::KernelKind,
    /// k in h = k·Δp.
    #[serde(default = "Sph::default_h_over_dx")]
    pub h_over_dx: f64,
    #[serde(default = "Sph::default_viscosity")]
    pub viscosity: viscosity::ViscosityModel,
    /// Particle shifting (none: the paper's schemes).
    #[serde(default)]
    pub shifting: shifting::ShiftingKind,
    /// A of the Fickian shift δr = -A h |v| Δt ∇C.
    #[serde(default = "Sph::default_shifting_coefficient")]
    pub shifting_coefficient: f64,
}

impl Default for Sph {
    /// The paper's: the Gaussian at h/dx = 1.33, Morris's viscosity, no shifting.
    fn default() -> Self {
        Sph {
            kernel: kernel::KernelKind::default(),
            h_over_dx: Self::default_h_over_dx(),
            viscosity: Self::default_viscosity(),
            shifting: shifting::ShiftingKind::default(),
            shifting_coefficient: Self::default_shifting_coefficient(),
        }
    }
}

impl Sph {
    fn default_h_over_dx() -> f64 {
        1.33
    }
    fn default_viscosity() -> viscosity::ViscosityModel {
        viscosity::ViscosityModel::Morris
    }
    /// Skillen et al. (2013) recommend 2 of their range 1 to 6.
    fn default_shifting_coefficient() -> f64 {
        2.0
    }

    pub fn check(&self) -> Result<(), InvalidValue> {
        within(
            "sph.h_over_dx",
            self.h_over_dx,
            1.0,
            4.0,
            "the kernel's width in particle spacings",
        )?;
        let coefficient = self.shifting_coefficient;
        if !(coefficient > 0.0 && coefficient <= 10.0) {
            return Err(InvalidValue::new(
                "sph.shifting_coefficient",
                coefficient,
                "allowed 0 < shifting_coefficient <= 10 (Skillen et al. use 1 to 6)",
            ));
        }
        Ok(())
    }

    /// The kernel of a lattice of `spacing`: h = k·Δp.
    pub fn kernel<const D: usize>(&self, spacing: f64) -> kernel::Kernel<D> {
        kernel::Kernel::new(self.kernel, self.h_over_dx * spacing)
    }
}
