//! WCSPH's own configuration, the `[wcsph]` table of a case: the sound speed of the
//! Tait equation of state, the options against particle-scale noise, the start, and the
//! balanced start's pressure solver (`[wcsph.balanced_start_solver]`, options prefix
//! `-balanced_start_`). Each value's range is checked here, and so is what WCSPH refuses
//! of the rest of the case: the ISPH-only options, and a moving boundary for the
//! balanced start.
use crate::boundary::Boundary;
use crate::physics::operators::PressureGradientForm;
use crate::physics::shifting::ShiftingKind;
use crate::physics::viscosity::ViscosityModel;
use crate::physics::{within, InvalidValue};
use crate::schemes::isph::config::{
    IsphConfig, PressureSolverConfig, Projection, ProjectionGradient, TimeIntegration, ViscousStep,
};
use serde::{Deserialize, Serialize};

/// `[wcsph]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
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
    /// The balanced start's two pressure Poisson solves.
    #[serde(default)]
    pub balanced_start_solver: PressureSolverConfig,
}

/// How WCSPH takes the initial state (`wcsph.start`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WcsphStart {
    /// The flow's velocity at the rest density (the paper's).
    #[default]
    RestDensity,
    /// The velocity projected as ISPH's first step does and the density of its pressure
    /// ([`super::balanced_start`]): no start-up sound wave.
    Balanced,
}

/// The largest initial Mach number accepted without `wcsph.force`.
const MACH_LIMIT: f64 = 0.3;

impl WcsphConfig {
    /// The ranges of `[wcsph]`, for a kernel whose support is `support_in_h` h.
    pub fn check(&self, support_in_h: f64) -> Result<(), InvalidValue> {
        if let Some(c) = self.sound_speed {
            within(
                "wcsph.sound_speed",
                c,
                1e-6,
                1e6,
                "c_s of eq. (16), in the flow's velocity units",
            )?;
        }
        let delta = self.density_diffusion;
        if !(0.0..=1.0).contains(&delta) {
            return Err(InvalidValue::new(
                "wcsph.density_diffusion",
                delta,
                "allowed 0 <= density_diffusion <= 1 (Molteni and Colagrossi use 0.1)",
            ));
        }
        let epsilon = self.artificial_stress;
        if !(0.0..=1.0).contains(&epsilon) {
            return Err(InvalidValue::new(
                "wcsph.artificial_stress",
                epsilon,
                "allowed 0 <= artificial_stress <= 1 (Monaghan 2000 uses 0.2)",
            ));
        }
        self.balanced_start_solver
            .check("wcsph.balanced_start_solver", support_in_h)
    }

    /// What WCSPH refuses of ISPH's table: the options of a pressure projection, which
    /// WCSPH has not (an `[isph]` table at its defaults, or only its solvers' tables, is
    /// ignored).
    pub fn refuse_isph_options(isph: &IsphConfig) -> Result<(), InvalidValue> {
        if isph.viscous_step != ViscousStep::Explicit {
            return Err(InvalidValue::new(
                "isph.viscous_step",
                format!("\"{}\"", isph.viscous_step.name()),
                "\"explicit\" for WCSPH: its sound-speed criterion h/(c_s + v) is far below \
                 the viscous one, so an implicit viscous step would not lengthen its steps \
                 (the implicit step is ISPH's)",
            ));
        }
        if isph.gradient != ProjectionGradient::Difference {
            return Err(InvalidValue::new(
                "isph.gradient",
                format!("\"{}\"", isph.gradient.name()),
                "\"difference\" for WCSPH: the corrected gradient is ISPH's projection's \
                 (WCSPH's pressure force has its own key, wcsph.pressure_gradient)",
            ));
        }
        if isph.time_integration != TimeIntegration::FirstOrder {
            return Err(InvalidValue::new(
                "isph.time_integration",
                format!("\"{}\"", isph.time_integration.name()),
                "\"first_order\" for WCSPH, which integrates in time with its own leapfrog \
                 (the key is ISPH's projection step)",
            ));
        }
        if isph.density_relaxation != 0.0 {
            return Err(InvalidValue::new(
                "isph.density_relaxation",
                isph.density_relaxation,
                "0 for WCSPH, whose density is a variable of its own (continuity) and whose \
                 pressure already follows the density error through the equation of state",
            ));
        }
        if isph.projection != Projection::Standard {
            return Err(InvalidValue::new(
                "isph.projection",
                format!("\"{}\"", isph.projection.name()),
                "\"standard\" for WCSPH, which has no pressure projection (its pressure comes \
                 from the equation of state)",
            ));
        }
        Ok(())
    }

    /// What WCSPH refuses of a boundary: the balanced start balances the flow against a
    /// wall at rest.
    pub fn check_boundary<const D: usize>(
        &self,
        boundary: &dyn Boundary<D>,
    ) -> Result<(), InvalidValue> {
        if self.start == WcsphStart::Balanced && !boundary.particles_rest() {
            return Err(InvalidValue::new(
                "wcsph.start",
                "\"balanced\"",
                format!(
                    "\"rest_density\" with domain.wall = \"{}\": the balanced start balances \
                     the flow against a resting wall",
                    boundary.name()
                ),
            ));
        }
        Ok(())
    }

    /// What WCSPH runs but warns about: Takeda's viscous term (eq. 13) on particles that
    /// nothing keeps in order. Its pair weight −ν Vᵦ (∇²W + G/3) is positive for pairs
    /// closer than about 1.08h (the nearest neighbours at h/dx = 1.33): only the sum
    /// over the farther ones makes it dissipative, and on a disordered set it is not.
    /// WCSPH's particles disorder in the vortex cores, and from there the term feeds
    /// particle-scale noise (`scripts/viscous_spectrum.py` measures its growth rate on a
    /// snapshot; bench/2026-12-25-wcsph-noise.md); ISPH's projection holds them closer
    /// to their lattice.
    pub fn caution(viscosity: ViscosityModel, shifting: ShiftingKind) -> Option<String> {
        (viscosity == ViscosityModel::Takeda && shifting == ShiftingKind::None).then(|| {
            "sph.viscosity = \"takeda\" in WCSPH without sph.shifting: Takeda's term \
             anti-diffuses the nearest pairs and stops being dissipative once the particles \
             disorder, so particle-scale noise grows in the cores (at nr = 126 the dipole's \
             vmax is 142% off by t = 14); sph.shifting = \"fickian\" keeps it stable (4.6%)"
                .to_string()
        })
    }

    /// The numerical sound speed: `wcsph.sound_speed`, or 10 × the initial maximum
    /// speed; an initial Mach number above 0.3 is refused unless `wcsph.force`.
    pub fn sound_speed(&self, initial_vmax: f64) -> Result<f64, InvalidValue> {
        let speed = match self.sound_speed {
            Some(c) => c,
            None if initial_vmax > 0.0 => 10.0 * initial_vmax,
            None => {
                return Err(InvalidValue::new(
                    "wcsph.sound_speed",
                    "unset",
                    "required when the initial flow is at rest",
                ))
            }
        };
        let mach = initial_vmax / speed;
        if mach > MACH_LIMIT && !self.force {
            return Err(InvalidValue::new(
                "wcsph.sound_speed",
                speed,
                format!(
                    "initial Mach number {mach:.3} > {MACH_LIMIT}; raise the sound speed or set \
                     wcsph.force = true"
                ),
            ));
        }
        Ok(speed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::{far_field::FarFieldWall, resting::RestingWall};
    use crate::physics::lattice::RingLattice;

    #[test]
    fn the_balanced_start_asks_the_boundary_whether_its_particles_rest() {
        let balanced = WcsphConfig {
            start: WcsphStart::Balanced,
            ..WcsphConfig::default()
        };
        let far = FarFieldWall::around(&RingLattice::default(), 1.0);
        let error = balanced.check_boundary::<2>(&far).unwrap_err().to_string();
        assert!(
            error.contains("`wcsph.start`") && error.contains("domain.wall = \"far_field\""),
            "{error}"
        );
        assert!(balanced.check_boundary::<2>(&RestingWall).is_ok());
        assert!(WcsphConfig::default().check_boundary::<2>(&far).is_ok());
    }

    #[test]
    fn the_isph_options_are_refused_with_the_reason() {
        assert!(WcsphConfig::refuse_isph_options(&IsphConfig::default()).is_ok());
        let projection = IsphConfig {
            projection: Projection::Incremental,
            ..IsphConfig::default()
        };
        let error = WcsphConfig::refuse_isph_options(&projection)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("`isph.projection`") && error.contains("no pressure projection"),
            "{error}"
        );
    }

    #[test]
    fn the_sound_speed_keeps_the_mach_number_low() {
        let config = WcsphConfig::default();
        assert_eq!(config.sound_speed(0.5).unwrap(), 5.0);
        assert!(config.sound_speed(0.0).is_err());
        let slow = WcsphConfig {
            sound_speed: Some(1.0),
            ..WcsphConfig::default()
        };
        let error = slow.sound_speed(0.5).unwrap_err().to_string();
        assert!(error.contains("Mach number 0.500"), "{error}");
        let forced = WcsphConfig {
            force: true,
            ..slow
        };
        assert_eq!(forced.sound_speed(0.5).unwrap(), 1.0);
    }
}
