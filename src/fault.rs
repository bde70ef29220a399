//! Faults on request, for the tests of what one failing rank does to a run:
//! `ISPH_TEST_FAULT=panic:RANK:STEP` panics rank RANK after step STEP, as a bug would;
//! `kill:RANK:STEP` kills it with SIGKILL, as the kernel's OOM killer would. Read once at
//! start; unset (always, outside the tests), it costs one comparison per step.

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
}

impl Fault {
    /// The fault `ISPH_TEST_FAULT` asks for, if any (a malformed value is ignored with a
    /// warning: it is a test hook, not an input).
    pub fn from_environment() -> Option<Fault> {
        let text = std::env::var("ISPH_TEST_FAULT").ok()?;
        let fault = Self::parse(&text);
        if fault.is_none() {
            log::warn!("ISPH_TEST_FAULT={text:?} ignored (expected panic|kill:RANK:STEP)");
        }
        fault
    }

    fn parse(text: &str) -> Option<Fault> {
        let mut parts = text.split(':');
        let (kind, rank, step) = (parts.next()?, parts.next()?, parts.next()?);
        let kind = match kind {
            "panic" => FaultKind::Panic,
            "kill" => FaultKind::Kill,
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
            FaultKind::Panic => panic!("ISPH_TEST_FAULT: rank {rank} panics after step {step}"),
            FaultKind::Kill => {
                log::warn!("ISPH_TEST_FAULT: rank {rank} kills itself after step {step}");
                let pid = std::process::id().to_string();
                let _ = std::process::Command::new("kill")
                    .args(["-9", &pid])
                    .status();
                std::thread::sleep(std::time::Duration::from_secs(60));
            }
        }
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
        assert_eq!(Fault::parse("panic:1"), None);
        assert_eq!(Fault::parse("panic:1:3:4"), None);
        assert_eq!(Fault::parse("stop:1:3"), None);
    }
}
