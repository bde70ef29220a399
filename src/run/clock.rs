//! The simulation clock: simulated time, with steps shortened to land exactly on the
//! snapshot times and the end.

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

#[cfg(test)]
mod tests {
    use super::*;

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
