//! Helpers shared by the topic modules: running `isph` under `mpirun` and reading its
//! output files.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub(crate) const BINARY: &str = env!("CARGO_BIN_EXE_isph");

pub(crate) fn case(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name)
}

/// Runs `isph args...` on `ranks` MPI ranks with a time limit (no test may hang).
pub(crate) fn isph(ranks: usize, args: &[&str]) -> Output {
    isph_with_env(ranks, args, &[])
}

/// `program` with the environment that lets mpirun run as root, oversubscribed, in this
/// thread's own Open MPI session directory.
pub(crate) fn mpi_command(program: &str) -> Command {
    let mut command = Command::new(program);
    command
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
        .env("OMPI_MCA_orte_tmpdir_base", session_base());
    command
}

/// Prefix of the per-process directories of `session_base` in the temporary directory.
const SESSION_PREFIX: &str = "isph-tests-ompi-";

/// A base for Open MPI's session directory (`ompi.<host>.<uid>`, made on a job's start
/// and removed when the last job under it ends) that no other thread shares. Two jobs
/// starting under one base as it is being made or removed race for it, and one of them
/// fails in orte_init ("mkdir: File exists"); the tests start many jobs at once. Jobs of
/// one thread run one after another, so they may share its base. The first call removes
/// the bases of test processes that have ended.
fn session_base() -> PathBuf {
    static CLEARED: std::sync::Once = std::sync::Once::new();
    let temp = std::env::temp_dir();
    CLEARED.call_once(|| {
        for entry in std::fs::read_dir(&temp).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix(SESSION_PREFIX) {
                if !Path::new("/proc").join(pid).exists() {
                    let _ = std::fs::remove_dir_all(entry.path());
                }
            }
        }
    });
    let thread = format!("{:?}", std::thread::current().id());
    let thread: String = thread.chars().filter(char::is_ascii_digit).collect();
    let base = temp
        .join(format!("{SESSION_PREFIX}{}", std::process::id()))
        .join(thread);
    std::fs::create_dir_all(&base).expect("cannot make an Open MPI session base");
    base
}

pub(crate) fn isph_with_env(ranks: usize, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = mpi_command("timeout");
    command
        .arg("300")
        .args([
            "mpirun",
            "--oversubscribe",
            "-n",
            &ranks.to_string(),
            BINARY,
        ])
        .args(args);
    for (key, value) in env {
        command.env(key, value);
    }
    let output = command.output().expect("cannot start mpirun");
    assert_ne!(output.status.code(), Some(124), "isph timed out: {args:?}");
    output
}

pub(crate) fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

pub(crate) fn assert_success(output: &Output) {
    assert!(output.status.success(), "isph failed:\n{}", stderr(output));
}

/// One whole dataset of `particles.vtkhdf`, e.g. "PointData/id".
pub(crate) fn read_dataset<T: hdf5::H5Type>(dir: &Path, name: &str) -> Vec<T> {
    let file = hdf5::File::open(dir.join("particles.vtkhdf")).unwrap();
    file.dataset(&format!("VTKHDF/{name}"))
        .unwrap()
        .read_raw()
        .unwrap()
}

/// The entries (file name, time) of a run's ParaView file series,
/// `particles.hdf.series`.
pub(crate) fn file_series(dir: &Path) -> Vec<(String, f64)> {
    let text = std::fs::read_to_string(dir.join("particles.hdf.series")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["file-series-version"], "1.0", "{text}");
    let names = json["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|file| file["name"].as_str().unwrap().to_string());
    names.zip(json_numbers(&text, "time")).collect()
}

/// The values of every `"key":` number in the JSON `text`, in order, read exactly
/// (serde_json's own parse of a float may be one unit in the last place off).
pub(crate) fn json_numbers(text: &str, key: &str) -> Vec<f64> {
    let tag = format!("\"{key}\":");
    text.split(&tag)
        .skip(1)
        .map(|rest| {
            let rest = rest.trim_start();
            let end = rest
                .find(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c)))
                .unwrap_or(rest.len());
            rest[..end].parse().unwrap()
        })
        .collect()
}

/// The file series that lists the snapshots at `times`, each in its own file.
pub(crate) fn series_of(times: &[f64]) -> Vec<(String, f64)> {
    let name = |k| format!("particles/{k:06}.vtkhdf");
    times
        .iter()
        .enumerate()
        .map(|(k, t)| (name(k), *t))
        .collect()
}

/// Last snapshot of a run: (ids, velocity rows, pressure), sorted by id.
pub(crate) fn last_snapshot(dir: &Path) -> (Vec<i64>, Vec<[f64; 3]>, Vec<f64>) {
    let counts: Vec<i64> = read_dataset(dir, "NumberOfPoints");
    let offsets: Vec<i64> = read_dataset(dir, "Steps/PointOffsets");
    let (start, n) = (
        *offsets.last().unwrap() as usize,
        *counts.last().unwrap() as usize,
    );
    let ids: Vec<i64> = read_dataset(dir, "PointData/id");
    let velocity: Vec<f64> = read_dataset(dir, "PointData/velocity");
    let pressure: Vec<f64> = read_dataset(dir, "PointData/pressure");
    let rows = (start..start + n)
        .map(|i| [velocity[3 * i], velocity[3 * i + 1], velocity[3 * i + 2]])
        .collect();
    (
        ids[start..start + n].to_vec(),
        rows,
        pressure[start..start + n].to_vec(),
    )
}

/// Columns of diagnostics.csv by name.
pub(crate) fn diagnostics(dir: &Path, column: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("diagnostics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let index = header
        .iter()
        .position(|h| *h == column)
        .unwrap_or_else(|| panic!("no column {column}"));
    lines
        .map(|line| line.split(',').nth(index).unwrap().parse().unwrap())
        .collect()
}

/// Largest absolute difference between two equally long sequences.
pub(crate) fn max_difference<'a>(
    a: impl IntoIterator<Item = &'a f64>,
    b: impl IntoIterator<Item = &'a f64>,
) -> f64 {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Largest absolute value.
pub(crate) fn max_magnitude<'a>(values: impl IntoIterator<Item = &'a f64>) -> f64 {
    values.into_iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Arguments running `case_file` into `dir` with `flags` and `--set` overrides.
pub(crate) fn case_args(
    case_file: &str,
    dir: &Path,
    flags: &[&str],
    overrides: &[&str],
) -> Vec<String> {
    let mut args = vec![
        case(case_file).to_str().unwrap().to_string(),
        "-o".into(),
        dir.to_str().unwrap().into(),
    ];
    args.extend(flags.iter().map(|f| f.to_string()));
    for o in overrides {
        args.extend(["--set".to_string(), o.to_string()]);
    }
    args
}

/// Runs `isph` with `args` (from [`case_args`]) on `ranks` ranks.
pub(crate) fn isph_args(ranks: usize, args: &[String]) -> Output {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    isph(ranks, &args)
}

/// Runs `case_file` with `--set` overrides on `ranks` ranks into `dir`; panics on failure.
pub(crate) fn run_case(ranks: usize, case_file: &str, dir: &Path, overrides: &[&str]) {
    assert_success(&isph_args(
        ranks,
        &case_args(case_file, dir, &[], overrides),
    ));
}

/// The largest velocity and pressure differences between the last snapshots of two runs
/// of the same particles, relative to the first run's largest values.
pub(crate) fn relative_differences(dir: &Path, other_dir: &Path) -> (f64, f64) {
    let (ids, velocity, pressure) = last_snapshot(dir);
    let (other_ids, other_velocity, other_pressure) = last_snapshot(other_dir);
    assert_eq!(ids, other_ids);
    let dv = max_difference(velocity.iter().flatten(), other_velocity.iter().flatten())
        / max_magnitude(velocity.iter().flatten());
    let dp = max_difference(&pressure, &other_pressure) / max_magnitude(&pressure);
    (dv, dp)
}

pub(crate) fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Runs the small dipole on `ranks` ranks into a fresh directory.
pub(crate) fn small_dipole(ranks: usize, dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        case("lamb_oseen_dipole.toml").to_str().unwrap().to_string(),
        "-o".into(),
        dir.to_str().unwrap().into(),
        "--set".into(),
        "domain.rings=32".into(),
        "--set".into(),
        "time.end=0.8".into(),
        "--set".into(),
        "output.interval=0.4".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    isph(ranks, &args)
}

/// Runs a case on 1, 2 and 3 ranks; returns the run directories and, for 2 and 3 ranks,
/// the largest velocity and pressure differences from the 1-rank run relative to its
/// largest values (particles matched by id).
pub(crate) fn compare_rank_counts(
    case_file: &str,
    overrides: &[&str],
) -> (Vec<tempfile::TempDir>, Vec<(f64, f64)>) {
    let dirs: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    for (k, dir) in dirs.iter().enumerate() {
        run_case(k + 1, case_file, dir.path(), overrides);
    }
    let (ids, reference, reference_p) = last_snapshot(dirs[0].path());
    let scale = max_magnitude(reference.iter().flatten());
    let p_scale = max_magnitude(&reference_p).max(f64::MIN_POSITIVE);
    let differences = dirs[1..]
        .iter()
        .map(|dir| {
            let (other_ids, velocity, pressure) = last_snapshot(dir.path());
            assert_eq!(ids, other_ids);
            let dv = max_difference(reference.iter().flatten(), velocity.iter().flatten());
            (
                dv / scale,
                max_difference(&reference_p, &pressure) / p_scale,
            )
        })
        .collect();
    (dirs, differences)
}

/// The snapshots each run directory holds, as h5py and pyvista read them
/// (`scripts/check_snapshots.py`, with the venv `scripts/setup` makes); panics with the
/// script's reason if any directory's snapshots cannot be read whole.
pub(crate) fn snapshots_listed(dirs: &[&Path]) -> Vec<usize> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup",
        python.display()
    );
    let output = Command::new(python)
        .arg(root.join("scripts/check_snapshots.py"))
        .args(dirs)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "check_snapshots.py: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|line| line.rsplit(' ').next().unwrap().parse().unwrap())
        .collect()
}
