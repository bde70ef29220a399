//! A kill at any instant loses at most the snapshot being written: the run is killed
//! (SIGKILL, by itself through the test hook `ISPH_TEST_FAULT`, see `src/fault.rs`)
//! inside its output writes, at every point between their HDF5 calls, fsyncs and renames,
//! and outside them, between steps; each time the files are opened with h5py and pyvista
//! (the index, the file series and the snapshot files they list) and the run is resumed
//! to its end, which must equal the uninterrupted run's to the
//! bit (one rank).
use crate::common::*;
use std::path::{Path, PathBuf};

/// The last snapshot of a run: ids, velocity rows, pressure.
type Snapshot = (Vec<i64>, Vec<[f64; 3]>, Vec<f64>);

/// The run: 32 steps (Δt = 0.5), a snapshot every second step (17 in all, t = 0, 1, ...).
const OVERRIDES: [&str; 3] = ["domain.rings=12", "time.end=16", "output.interval=1"];

/// The write points tried: 45 in a row, more than one snapshot's whole write (its file,
/// the index and the file series: 18, 18 and 3 points with this case's 9 point arrays;
/// the empty index and series at the start are 12), in the writes of the second and
/// third snapshots (points 52 to 90 and 91 to 129).
const WRITE_POINTS: std::ops::RangeInclusive<usize> = 66..=110;

/// The steps after which a kill outside the writes is tried.
const STEPS: std::ops::RangeInclusive<usize> = 1..=30;

struct Killed {
    fault: String,
    /// What was written last before the kill (for a kill inside a write).
    after: Option<String>,
    /// Snapshots of the run up to the last step it logged, and those the index lists.
    due: usize,
    listed: usize,
    /// Those the file series lists: as many, or one fewer after a kill between the
    /// index's rename and the series'.
    in_series: usize,
}

fn run(dir: &Path, flags: &[&str], fault: Option<&str>) -> std::process::Output {
    let args = case_args("lamb_oseen_dipole.toml", dir, flags, &OVERRIDES);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let env: Vec<(&str, &str)> = fault.map(|f| ("ISPH_TEST_FAULT", f)).into_iter().collect();
    isph_with_env(1, &args, &env)
}

/// Copies what a reader opens (the index, the file series and the snapshot files) to `to`.
fn copy_snapshots(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("particles")).unwrap();
    for name in ["particles.vtkhdf", "particles.hdf.series"] {
        std::fs::copy(from.join(name), to.join(name)).unwrap();
    }
    for entry in std::fs::read_dir(from.join("particles")).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, to.join("particles").join(path.file_name().unwrap())).unwrap();
    }
}

/// Runs the case with `fault`, checks and copies what the kill left (to `killedTRIAL`),
/// and resumes it to the end, which must be the uninterrupted run's (`times`, `end`).
fn kill_and_resume(
    work: &Path,
    trial: usize,
    fault: &str,
    times: &[f64],
    end: &Snapshot,
) -> (Killed, PathBuf) {
    let dir = work.join(format!("run{trial}"));
    let output = run(&dir, &[], Some(fault));
    let text = stderr(&output);
    assert!(!output.status.success(), "{fault}: not killed\n{text}");
    assert!(text.contains("signal 9"), "{fault}\n{text}");
    let after = text.lines().find_map(|line| {
        line.split_once(", after ")
            .map(|(_, what)| what.to_string())
    });
    assert_eq!(
        after.is_some(),
        fault.starts_with("kill-in-write"),
        "{text}"
    );
    let logged = diagnostics(&dir, "time").last().copied().unwrap();
    let due = times.iter().filter(|&&t| t <= logged).count();
    let listed: Vec<f64> = read_dataset(&dir, "Steps/Values");
    assert_eq!(listed, times[..listed.len()], "{fault}");
    let in_series = file_series(&dir);
    assert_eq!(in_series, series_of(&times[..in_series.len()]), "{fault}");
    let copy = work.join(format!("killed{trial}"));
    copy_snapshots(&dir, &copy);
    // Resumed to the end: the uninterrupted run's snapshots and end state, exactly.
    assert_success(&run(&dir, &["--resume"], None));
    let resumed_times: Vec<f64> = read_dataset(&dir, "Steps/Values");
    assert_eq!(resumed_times, times, "{fault}");
    assert_eq!(file_series(&dir), series_of(times), "{fault}");
    assert!(
        last_snapshot(&dir) == *end,
        "{fault}: the end state differs"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    let killed = Killed {
        fault: fault.to_string(),
        after,
        due,
        listed: listed.len(),
        in_series: in_series.len(),
    };
    (killed, copy)
}

#[test]
fn a_kill_anywhere_loses_at_most_the_snapshot_being_written() {
    let whole = tempfile::tempdir().unwrap();
    assert_success(&run(whole.path(), &[], None));
    let times: Vec<f64> = read_dataset(whole.path(), "Steps/Values");
    assert_eq!(times.len(), 17);
    let end = last_snapshot(whole.path());

    let faults: Vec<String> = WRITE_POINTS
        .map(|n| format!("kill-in-write:{n}"))
        .chain(STEPS.map(|step| format!("kill:0:{step}")))
        .collect();
    let work = tempfile::tempdir().unwrap();
    // Two trials at a time (one rank each), in the order of the faults.
    let results: Vec<(Killed, PathBuf)> = std::thread::scope(|scope| {
        let halves: Vec<_> = [0, 1]
            .map(|half| {
                let (faults, work, times, end) = (&faults, work.path(), &times, &end);
                scope.spawn(move || {
                    (half..faults.len())
                        .step_by(2)
                        .map(|trial| kill_and_resume(work, trial, &faults[trial], times, end))
                        .collect::<Vec<_>>()
                })
            })
            .into_iter()
            .collect();
        let mut halves: Vec<_> = halves.into_iter().map(|h| h.join().unwrap()).collect();
        let (odd, even) = (halves.pop().unwrap(), halves.pop().unwrap());
        let mut merged = Vec::new();
        let mut odd = odd.into_iter();
        for first in even {
            merged.push(first);
            merged.extend(odd.next());
        }
        merged
    });
    let (killed, copies): (Vec<Killed>, Vec<PathBuf>) = results.into_iter().unzip();

    // Read as a user would, with h5py and pyvista: whole, as many steps as listed.
    let paths: Vec<&Path> = copies.iter().map(|p| p.as_path()).collect();
    let opened = snapshots_listed(&paths);
    for (k, steps) in killed.iter().zip(&opened) {
        assert_eq!(*steps, k.listed, "{}", k.fault);
    }
    let inside: Vec<&Killed> = killed.iter().filter(|k| k.after.is_some()).collect();
    let outside: Vec<&Killed> = killed.iter().filter(|k| k.after.is_none()).collect();
    // Beyond the snapshot being written, none lost; between steps, none at all.
    for k in &inside {
        assert!(
            k.listed + 1 >= k.due && k.listed <= k.due,
            "{}: {} snapshots due, {} listed",
            k.fault,
            k.due,
            k.listed
        );
        assert!(
            k.in_series + 1 >= k.listed && k.in_series <= k.listed,
            "{}: {} snapshots in the index, {} in the file series",
            k.fault,
            k.listed,
            k.in_series
        );
    }
    for k in &outside {
        assert_eq!(k.listed, k.due, "{}", k.fault);
        assert_eq!(k.in_series, k.listed, "{}", k.fault);
    }
    let series_behind = inside.iter().filter(|k| k.in_series < k.listed).count();
    let in_progress_lost = inside.iter().filter(|k| k.listed < k.due).count();
    let mut places: Vec<&str> = inside.iter().filter_map(|k| k.after.as_deref()).collect();
    places.sort();
    places.dedup();
    for place in [
        "snapshot file created",
        "velocity",
        "snapshot file closed",
        "synced",
        "renamed",
        "index created",
        "index closed",
        "series written",
    ] {
        assert!(places.contains(&place), "no kill after {place}: {places:?}");
    }
    eprintln!(
        "kills inside writes: {} (at {} places: {}), the snapshot being written lost by {}, \
         the file series one behind the index after {}; kills between steps: {}; earlier \
         snapshots lost: 0; resumes finished: {}",
        inside.len(),
        places.len(),
        places.join(", "),
        in_progress_lost,
        series_behind,
        outside.len(),
        killed.len()
    );
}
