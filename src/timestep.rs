//! Time-step selection (section II: CFL 1/8 on h) and the simulation clock.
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
    /// (`time.viscosity = "implicit"`).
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

/// Simulated time, with steps shortened to land exactly on snapshot times and the end.
#[derive(Debug, Clone)]
pub struct Clock {
    pub time: f64,
    pub step: usize,
    end: f64,
    interval: f64,
    next_snapshot: f64,
    max_steps: Option<usize>,
}

impl Clock {
    pub fn new(end: f64, interval: f64, max_steps: Option<usize>) -> Self {
        Clock {
            time: 0.0,
            step: 0,
            end,
            interval,
            next_snapshot: interval.min(end),
            max_steps,
        }
    }

    /// Continues from step `step` at a snapshot `time` of a run with this clock: the
    /// next snapshot time is found as the original clock found it, by adding intervals.
    pub fn resume(&mut self, time: f64, step: usize) {
        self.time = time;
        self.step = step;
        while self.next_snapshot < self.end && time >= self.next_snapshot * (1.0 - 1e-12) {
            self.next_snapshot = (self.next_snapshot + self.interval).min(self.end);
        }
    }

    /// True once the end time (or the step limit) is reached.
    pub fn finished(&self) -> bool {
        self.time >= self.end * (1.0 - 1e-12) || self.max_steps.is_some_and(|m| self.step >= m)
    }

    /// `dt`, shortened so that a whole number of equal steps reaches the next snapshot
    /// time: the interval left is split into ⌈left/dt⌉ equal parts. Time steps thus
    /// change smoothly instead of ending each interval with one short step, which the
    /// projection would answer with a pressure spike.
    pub fn clip(&self, dt: f64) -> f64 {
        let remaining = self.next_snapshot - self.time;
        let parts = (remaining / dt * (1.0 - 1e-12)).ceil().max(1.0);
        remaining / parts
    }

    /// Advances by `dt`; returns true if a snapshot is due now.
    pub fn advance(&mut self, dt: f64) -> bool {
        self.time += dt;
        self.step += 1;
        let due = self.time >= self.next_snapshot * (1.0 - 1e-12);
        if due {
            self.time = self.time.max(self.next_snapshot);
            if (self.time - self.next_snapshot).abs() < 1e-9 * self.interval {
                self.time = self.next_snapshot;
            }
            self.next_snapshot = (self.next_snapshot + self.interval).min(self.end);
        }
        due || self.finished()
    }

    /// Steps needed for `end` at a steady `dt` (estimate for `--check` and the ETA).
    pub fn estimated_steps(&self, dt: f64) -> usize {
        let steps = ((self.end - self.time) / dt).ceil() as usize;
        self.max_steps.map_or(steps, |m| steps.min(m))
    }
}

/// Where a resumed run starts (read by [`crate::resume`], used by the time loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResumePoint {
    pub time: f64,
    pub step: usize,
    /// Δt of the step that reached `time` (0 at t = 0).
    pub last_dt: f64,
    /// vmax of the initial state (step 0).
    pub initial_vmax: f64,
    /// Kinetic energy of the initial state (0 if `diagnostics.csv` lacks it).
    pub initial_kinetic_energy: f64,
    /// (time, kinetic energy) of the step with the lowest energy up to `step`, for the
    /// energy-gain check (None if `diagnostics.csv` lacks the energy).
    pub lowest_kinetic_energy: Option<(f64, f64)>,
    /// (time, kinetic energy, enstrophy) of the last step up to `step` whose vorticity was
    /// measured (`output.vorticity_interval`), where the next budget starts (None if
    /// `diagnostics.csv` lacks the columns).
    pub last_vorticity_measurement: Option<(f64, f64, f64)>,
    /// Wall seconds of the run up to `step`, over all its earlier parts.
    pub elapsed_seconds: f64,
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

    #[test]
    fn clock_lands_on_snapshots_and_end() {
        let mut clock = Clock::new(1.0, 0.25, None);
        let mut snapshots = Vec::new();
        while !clock.finished() {
            let dt = clock.clip(0.07);
            if clock.advance(dt) {
                snapshots.push(clock.time);
            }
        }
        assert_eq!(snapshots, vec![0.25, 0.5, 0.75, 1.0]);
    }

    #[test]
    fn a_resumed_clock_takes_the_same_steps() {
        let steps = |clock: &mut Clock| {
            let mut times = Vec::new();
            while !clock.finished() {
                let dt = clock.clip(0.07);
                clock.advance(dt);
                times.push((clock.step, clock.time));
            }
            times
        };
        let whole = steps(&mut Clock::new(1.0, 0.25, None));
        let (step, time) = whole[whole.iter().position(|&(_, t)| t == 0.5).expect("0.5")];
        let mut resumed = Clock::new(1.0, 0.25, None);
        resumed.resume(time, step);
        let rest = steps(&mut resumed);
        assert_eq!(&whole[step..], &rest[..]);
    }
}
