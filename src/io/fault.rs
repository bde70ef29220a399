//! Faults on request, for the tests of what a failure does to a run. Set
//! `ISPH_TEST_FAULT` to one of:
//! - `panic:RANK:STEP`: rank RANK panics after step STEP, as a bug would;
//! - `kill:RANK:STEP`: it kills itself with SIGKILL, as the kernel's OOM killer would;
//! - `disk-full:RANK:STEP`: from then on it may write files of at most
//!   [`DISK_FULL_BYTES`] (its file-size limit is lowered with `prlimit`; the caller ignores
//!   SIGXFSZ, so a longer write fails with EFBIG, as on a full disk);
//! - `kill-in-write:N`: the writer kills itself at the N-th point of its output writes
//!   (counted over the run, 1 first; [`write_point`] marks them between the HDF5 calls,
//!   the fsync and the rename of every file), and says where.
//!
//! Read once at start; unset (always, outside the tests), it costs one comparison per
//! step and per write point.
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// A requested fault: the rank and the step after which it happens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    pub kind: FaultKind,
    pub rank: usize,
    pub step: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    Panic,
    Kill,
    DiskFull,
}

/// The file-size limit of `disk-full` (bytes): far below a snapshot of the tests' runs,
/// above their `diagnostics.csv`.
pub const DISK_FULL_BYTES: u64 = 65536;

const VARIABLE: &str = "ISPH_TEST_FAULT";

impl Fault {
    /// The step fault `ISPH_TEST_FAULT` asks for, if any (a malformed value is ignored
    /// with a warning: it is a test hook, not an input).
    pub fn from_environment() -> Option<Fault> {
        let text = std::env::var(VARIABLE).ok()?;
        if kill_in_write_point(&text).is_some() {
            return None;
        }
        let fault = Self::parse(&text);
        if fault.is_none() {
            log::warn!(
                "{VARIABLE}={text:?} ignored (expected panic|kill|disk-full:RANK:STEP or \
                 kill-in-write:N)"
            );
        }
        fault
    }

    fn parse(text: &str) -> Option<Fault> {
        let mut parts = text.split(':');
        let (kind, rank, step) = (parts.next()?, parts.next()?, parts.next()?);
        let kind = match kind {
            "panic" => FaultKind::Panic,
            "kill" => FaultKind::Kill,
            "disk-full" => FaultKind::DiskFull,
            _ => return None,
        };
        parts.next().is_none().then_some(())?;
        Some(Fault {
            kind,
            rank: rank.parse().ok()?,
            step: step.parse().ok()?,
        })
    }

    /// Strikes if this is the rank and step of the fault.
    pub fn strike(fault: Option<Fault>, rank: usize, step: usize) {
        let Some(fault) = fault.filter(|f| (f.rank, f.step) == (rank, step)) else {
            return;
        };
        match fault.kind {
            FaultKind::Panic => panic!("{VARIABLE}: rank {rank} panics after step {step}"),
            FaultKind::Kill => {
                log::warn!("{VARIABLE}: rank {rank} kills itself after step {step}");
                kill_this_process();
            }
            FaultKind::DiskFull => {
                log::warn!(
                    "{VARIABLE}: rank {rank} may write at most {DISK_FULL_BYTES} bytes a \
                     file after step {step}"
                );
                let pid = std::process::id().to_string();
                let limit = format!("--fsize={DISK_FULL_BYTES}:");
                let status = std::process::Command::new("prlimit")
                    .args(["--pid", &pid, &limit])
                    .status();
                if !status.as_ref().is_ok_and(|s| s.success()) {
                    log::warn!("{VARIABLE}: prlimit failed: {status:?}");
                }
            }
        }
    }
}

fn kill_this_process() {
    let pid = std::process::id().to_string();
    let _ = std::process::Command::new("kill")
        .args(["-9", &pid])
        .status();
    std::thread::sleep(std::time::Duration::from_secs(60));
}

/// N of `kill-in-write:N`.
fn kill_in_write_point(text: &str) -> Option<usize> {
    text.strip_prefix("kill-in-write:")?.parse().ok()
}

/// Marks a point of an output write, just after `what` was written: with
/// `kill-in-write:N`, the N-th such point of the run kills the process.
pub fn write_point(what: &str) {
    static TARGET: OnceLock<Option<usize>> = OnceLock::new();
    static POINTS: AtomicUsize = AtomicUsize::new(0);
    let target = TARGET.get_or_init(|| {
        std::env::var(VARIABLE)
            .ok()
            .and_then(|text| kill_in_write_point(&text))
    });
    let Some(target) = *target else {
        return;
    };
    let point = POINTS.fetch_add(1, Ordering::Relaxed) + 1;
    if point == target {
        eprintln!("{VARIABLE}: killed at write point {point}, after {what}");
        kill_this_process();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse() {
        let panic = Fault {
            kind: FaultKind::Panic,
            rank: 1,
            step: 3,
        };
        assert_eq!(Fault::parse("panic:1:3"), Some(panic));
        assert_eq!(
            Fault::parse("kill:0:2").map(|f| f.kind),
            Some(FaultKind::Kill)
        );
        assert_eq!(
            Fault::parse("disk-full:0:2").map(|f| f.kind),
            Some(FaultKind::DiskFull)
        );
        assert_eq!(Fault::parse("panic:1"), None);
        assert_eq!(Fault::parse("panic:1:3:4"), None);
        assert_eq!(Fault::parse("stop:1:3"), None);
        assert_eq!(kill_in_write_point("kill-in-write:17"), Some(17));
        assert_eq!(kill_in_write_point("kill-in-write:x"), None);
        assert_eq!(kill_in_write_point("kill:0:1"), None);
    }
}
