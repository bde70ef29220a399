//! The Tait equation of state of WCSPH, eq. (16), and its inverse.

/// Tait equation of state, eq. (16): p = ρ₀c²/γ ((ρ/ρ₀)^γ - 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaitEquationOfState {
    pub rest_density: f64,
    pub sound_speed: f64,
    pub gamma: f64,
}

impl TaitEquationOfState {
    /// The paper's γ = 7.
    pub fn new(rest_density: f64, sound_speed: f64) -> Self {
        TaitEquationOfState {
            rest_density,
            sound_speed,
            gamma: 7.0,
        }
    }

    pub fn pressure(&self, density: f64) -> f64 {
        let ratio = density / self.rest_density;
        // An integer γ (the paper's 7) by multiplications: a fifth of powf's time, to
        // round-off the same.
        let power = if self.gamma.fract() == 0.0 && self.gamma.abs() <= 16.0 {
            ratio.powi(self.gamma as i32)
        } else {
            ratio.powf(self.gamma)
        };
        self.stiffness() * (power - 1.0)
    }

    /// The inverse: ρ = ρ₀ (1 + p/B)^{1/γ}, B = ρ₀c²/γ.
    pub fn density(&self, pressure: f64) -> f64 {
        self.rest_density * (1.0 + pressure / self.stiffness()).powf(1.0 / self.gamma)
    }

    /// B = ρ₀c²/γ.
    fn stiffness(&self) -> f64 {
        self.rest_density * self.sound_speed * self.sound_speed / self.gamma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tait_pressure() {
        let eos = TaitEquationOfState::new(1.0, 5.0);
        assert_eq!(eos.pressure(1.0), 0.0);
        let p = eos.pressure(1.01);
        assert!((p - 25.0 / 7.0 * (1.01f64.powi(7) - 1.0)).abs() < 1e-12);
        // Linearised: dp/dρ = c² at ρ₀.
        let slope = (eos.pressure(1.0 + 1e-7) - eos.pressure(1.0 - 1e-7)) / 2e-7;
        assert!((slope - 25.0).abs() < 1e-5);
        for p in [-0.3, -1e-4, 0.0, 2e-3, 0.7] {
            assert!((eos.pressure(eos.density(p)) - p).abs() < 1e-12);
        }
    }
}
