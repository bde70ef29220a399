//! The time step's stability criteria (section II: CFL 1/8 on h); each scheme declares
//! which apply to it.
//!
//! dt = CFL · min( h / v_max,                convective
//!                 h² / ν,                   viscous diffusion (explicit viscous step only)
//!                 √(h / a_max),             acceleration
//!                 h / (c_s + v_max) )       sound (WCSPH only)
//! with v_max, a_max the largest particle speed and acceleration over all ranks.

/// The criterion that set a time step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    Convective,
    Viscous,
    Acceleration,
    Sound,
    Fixed,
}

/// Parameters of the stability criteria.
#[derive(Debug, Clone, Copy)]
pub struct StabilityLimits {
    pub h: f64,
    /// The kinematic viscosity ν.
    pub nu: f64,
    /// Whether h²/ν limits the step: not when the viscous term is implicit
    /// (`isph.viscous_step = "implicit"`).
    pub viscous_criterion: bool,
    pub cfl: f64,
    pub sound_speed: Option<f64>,
    pub fixed: Option<f64>,
}

impl StabilityLimits {
    /// The stable step for the current largest speed and acceleration.
    pub fn dt(&self, vmax: f64, amax: f64) -> (f64, Limit) {
        if let Some(dt) = self.fixed {
            return (dt, Limit::Fixed);
        }
        let mut best = (f64::INFINITY, Limit::Convective);
        let mut consider = |dt: f64, limit: Limit| {
            if dt.is_finite() && dt > 0.0 && dt < best.0 {
                best = (dt, limit);
            }
        };
        if self.viscous_criterion {
            consider(self.h * self.h / self.nu, Limit::Viscous);
        }
        if vmax > 0.0 {
            consider(self.h / vmax, Limit::Convective);
        }
        if amax > 0.0 {
            consider((self.h / amax).sqrt(), Limit::Acceleration);
        }
        if let Some(c) = self.sound_speed {
            consider(self.h / (c + vmax), Limit::Sound);
        }
        (self.cfl * best.0, best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn criteria() {
        let limits = StabilityLimits {
            h: 0.2,
            nu: 0.01,
            viscous_criterion: true,
            cfl: 0.125,
            sound_speed: None,
            fixed: None,
        };
        let (dt, limit) = limits.dt(0.5, 0.0);
        assert_eq!(limit, Limit::Convective);
        assert!((dt - 0.125 * 0.4).abs() < 1e-15);
        let (_, limit) = limits.dt(0.5, 100.0);
        assert_eq!(limit, Limit::Acceleration);
        let sound = StabilityLimits {
            sound_speed: Some(5.0),
            ..limits
        };
        assert_eq!(sound.dt(0.5, 0.0).1, Limit::Sound);
        // Slow flow: viscosity sets the step, unless it is implicit.
        assert_eq!(limits.dt(0.01, 0.0).1, Limit::Viscous);
        let implicit = StabilityLimits {
            viscous_criterion: false,
            ..limits
        };
        let (dt, limit) = implicit.dt(0.01, 0.0);
        assert_eq!(limit, Limit::Convective);
        assert!((dt - 0.125 * 0.2 / 0.01).abs() < 1e-12);
    }
}
