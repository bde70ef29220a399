//! Progress on long runs and log lines that do not break the bar.
//!
//! Rank 0 shows an `indicatif` bar on stderr when stderr is a terminal, with simulated
//! time, step, Δt, KSP iterations and ETA; otherwise it prints a plain log line every
//! few seconds. Log records go through the bar (`suspend`) so they never tear it.
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

static BAR: Mutex<Option<ProgressBar>> = Mutex::new(None);

/// Logger writing `[isph] LEVEL message` to stderr (rank 0: info and above; other
/// ranks: warnings and errors, prefixed with the rank).
struct Logger {
    rank: i32,
    level: log::LevelFilter,
}

impl log::Log for Logger {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        metadata.level() <= self.level
    }

    fn log(&self, record: &log::Record) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let line = if self.rank == 0 {
            format!(
                "[isph] {}: {}",
                record.level().as_str().to_lowercase(),
                record.args()
            )
        } else {
            format!(
                "[isph rank {}] {}: {}",
                self.rank,
                record.level().as_str().to_lowercase(),
                record.args()
            )
        };
        match BAR.lock().ok().and_then(|bar| bar.clone()) {
            Some(bar) => bar.suspend(|| write_line(&line)),
            None => write_line(&line),
        }
    }

    fn flush(&self) {}
}

/// Writes `line` and its newline to stderr in one write: mpirun forwards each rank's
/// stderr as it reads it, so a line written in pieces (as `eprintln!` may write it) can
/// be split by another rank's line; one write of a short line to a pipe is atomic.
pub fn write_line(line: &str) {
    use std::io::Write;
    let mut bytes = Vec::with_capacity(line.len() + 1);
    bytes.extend_from_slice(line.as_bytes());
    bytes.push(b'\n');
    // Nothing is left to report a failed write of the error output to.
    let _ = std::io::stderr().lock().write_all(&bytes);
}

/// Installs the logger (once per process; later calls are ignored). `ISPH_LOG=debug`
/// raises the verbosity.
pub fn init_logging(rank: i32) {
    let verbose = std::env::var("ISPH_LOG")
        .map(|v| v.eq_ignore_ascii_case("debug"))
        .unwrap_or(false);
    let level = match (rank, verbose) {
        (_, true) => log::LevelFilter::Debug,
        (0, false) => log::LevelFilter::Info,
        _ => log::LevelFilter::Warn,
    };
    if log::set_boxed_logger(Box::new(Logger { rank, level })).is_ok() {
        log::set_max_level(level);
    }
}

/// Progress of a run in simulated time.
pub struct Progress {
    bar: Option<ProgressBar>,
    enabled: bool,
    start: f64,
    end: f64,
    started: Instant,
    last_line: Instant,
}

const LOG_EVERY: Duration = Duration::from_secs(10);

impl Progress {
    /// Progress from simulated time `start` to `end`; shown only where `enabled` (rank 0).
    pub fn new(enabled: bool, start: f64, end: f64) -> Self {
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::with_draw_target(Some(1000), ProgressDrawTarget::stderr());
            bar.set_style(
                ProgressStyle::with_template(
                    "{bar:30.cyan/blue} {percent:>3}% {msg} [{elapsed_precise}, ETA {eta}]",
                )
                .expect("valid template"),
            );
            *BAR.lock().unwrap() = Some(bar.clone());
            bar
        });
        Progress {
            bar,
            enabled,
            start,
            end,
            started: Instant::now(),
            last_line: Instant::now(),
        }
    }

    /// Reports the state after a step.
    pub fn update(&mut self, time: f64, step: usize, dt: f64, ksp_iterations: Option<usize>) {
        if !self.enabled {
            return;
        }
        let iterations = ksp_iterations
            .map(|n| format!(", KSP {n} its"))
            .unwrap_or_default();
        let message = format!(
            "t = {time:.4}/{:.4}, step {step}, dt = {dt:.3e}{iterations}",
            self.end
        );
        let fraction = ((time - self.start) / (self.end - self.start)).clamp(0.0, 1.0);
        match &self.bar {
            Some(bar) => {
                bar.set_position((fraction * 1000.0) as u64);
                bar.set_message(message);
            }
            None if self.last_line.elapsed() >= LOG_EVERY => {
                self.last_line = Instant::now();
                let elapsed = self.started.elapsed().as_secs_f64();
                let eta = if fraction > 0.0 {
                    elapsed * (1.0 - fraction) / fraction
                } else {
                    f64::NAN
                };
                log::info!(
                    "{message} ({:.0}%, {elapsed:.0} s elapsed, ETA {eta:.0} s)",
                    fraction * 100.0
                );
            }
            None => {}
        }
    }

    /// Removes the bar.
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
            *BAR.lock().unwrap() = None;
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}
