//! A run's snapshots as a time series that no kill can tear: `particles.vtkhdf`, an index
//! (see [`crate::io::vtkhdf`]) over one file per snapshot in `particles/`.
//!
//! A snapshot is written to a temporary file, flushed to the disk (fsync) and renamed to
//! `particles/NNNNNN.vtkhdf`; then the index of every snapshot so far is written the same
//! way and renamed over `particles.vtkhdf`. A rename replaces a name at once, so at any
//! instant `particles.vtkhdf` is the last complete index, over complete snapshot files: a
//! kill or a full disk loses at most the snapshot being written, never an earlier one
//! (what is left is a `.tmp` file, removed when the series is reopened). Each snapshot
//! file is also a time series of one step that pyvista and ParaView open alone.
//!
//! The index rewrites only metadata (a virtual dataset maps each snapshot file's
//! arrays), so writing it costs little next to a snapshot; the bulk data is written once.
//!
//! After the index, the same way, `particles.hdf.series`: ParaView's file-series list
//! (JSON) of the snapshot files with their times, for a ParaView whose VTKHDF reader
//! knows no time steps (5.11, Debian 12's; it registers `.hdf` and `.hdf.series`, not
//! `.vtkhdf`). It lags the index by at most the snapshot being written, and is
//! rewritten from the index when the series is reopened.
use super::vtkhdf::{self, Snapshot, Step};
use crate::physics::particles::ColumnSpec;
use std::path::{Path, PathBuf};

/// The cause is in the message (not an error source), so that a chain printed on one line
/// names it once.
#[derive(Debug, thiserror::Error)]
pub enum SeriesError {
    #[error("cannot write {path}: {cause}")]
    Hdf5 { path: PathBuf, cause: hdf5::Error },
    #[error("cannot write {path}: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("cannot read {path}: {cause}")]
    Read { path: PathBuf, cause: hdf5::Error },
    #[error(
        "{0} has no snapshot directory beside it: it was written by an isph that kept \
         every snapshot in one file, which this version cannot continue"
    )]
    OneFileLayout(PathBuf),
    #[error("the snapshot's point arrays ({found}) are not the run's ({expected})")]
    Columns { found: String, expected: String },
}

/// The snapshot files of the series whose index is `index`: the directory beside it
/// named for it without extension (`particles.vtkhdf` → `particles/`).
pub fn snapshot_directory(index: &Path) -> PathBuf {
    index.with_extension("")
}

/// The ParaView file series beside the index `index` (`particles.vtkhdf` →
/// `particles.hdf.series`): the snapshot files and their times.
pub fn series_file(index: &Path) -> PathBuf {
    index.with_extension("hdf.series")
}

/// The text of a ParaView file series (`.series`, JSON) of the files `files` (relative
/// to its directory) at the times of `steps`, one file a line.
fn series_text(steps: &[Step], files: &[String]) -> String {
    let entries: Vec<String> = steps
        .iter()
        .zip(files)
        .map(|(step, file)| {
            let entry = serde_json::json!({ "name": file, "time": step.time });
            format!("    {entry}")
        })
        .collect();
    let files = if entries.is_empty() {
        String::new()
    } else {
        format!("\n{}\n  ", entries.join(",\n"))
    };
    format!("{{\n  \"file-series-version\": \"1.0\",\n  \"files\": [{files}]\n}}\n")
}

/// The name of the `k`-th snapshot file, relative to the index's directory.
fn snapshot_name(index: &Path, k: usize) -> String {
    let directory = snapshot_directory(index);
    let stem = directory
        .file_name()
        .expect("a file name")
        .to_string_lossy();
    format!("{stem}/{k:06}.vtkhdf")
}

/// The file of the last snapshot listed by the index `index` (`None` if it lists none).
pub fn last_snapshot_file(index: &Path) -> Result<Option<PathBuf>, SeriesError> {
    let steps = vtkhdf::read_steps(index).map_err(|cause| SeriesError::Read {
        path: index.to_path_buf(),
        cause,
    })?;
    if steps.is_empty() {
        return Ok(None);
    }
    if !snapshot_directory(index).is_dir() {
        return Err(SeriesError::OneFileLayout(index.to_path_buf()));
    }
    let parent = index.parent().unwrap_or(Path::new("."));
    Ok(Some(parent.join(snapshot_name(index, steps.len() - 1))))
}

/// Makes `path` by `write` under a temporary name in the same directory, flushes it to
/// the disk and renames it into place (then the directory too): the file at `path` is
/// either the old one or the complete new one, whatever stops the process. On an error
/// the temporary file is removed.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), SeriesError>,
) -> Result<(), SeriesError> {
    let temporary = PathBuf::from(format!("{}.tmp", path.display()));
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |cause| SeriesError::Io { path, cause }
    };
    let result = write(&temporary)
        .and_then(|()| sync(&temporary).map_err(io(&temporary)))
        .and_then(|()| {
            crate::io::fault::write_point("synced");
            std::fs::rename(&temporary, path).map_err(io(path))
        });
    if result.is_err() {
        let _ = std::fs::remove_file(&temporary);
        return result;
    }
    crate::io::fault::write_point("renamed");
    let directory = path.parent().unwrap_or(Path::new("."));
    sync(directory).map_err(io(directory))
}

/// fsync of a file or directory.
fn sync(path: &Path) -> std::io::Result<()> {
    std::fs::File::open(path)?.sync_all()
}

/// Appends snapshots to the series of an index (rank 0).
pub struct SnapshotSeries {
    index: PathBuf,
    steps: Vec<Step>,
    /// The point arrays of the series (known from its first snapshot).
    columns: Option<Vec<String>>,
}

impl SnapshotSeries {
    /// A new, empty series at `index` (an index of no steps), removing the snapshot files
    /// an earlier run left in its directory.
    pub fn create(index: &Path) -> Result<Self, SeriesError> {
        let directory = snapshot_directory(index);
        std::fs::create_dir_all(&directory).map_err(|cause| SeriesError::Io {
            path: directory.clone(),
            cause,
        })?;
        let series = SnapshotSeries {
            index: index.to_path_buf(),
            steps: Vec::new(),
            columns: None,
        };
        series.remove_files_from(0)?;
        series.write_index(&[], &[])?;
        series.write_series(&[])?;
        Ok(series)
    }

    /// Reopens the series at `index` to append after its last snapshot, removing what a
    /// write cut short left (temporary files, snapshot files the index does not list),
    /// and rewrites the file series from the index.
    pub fn open(index: &Path) -> Result<Self, SeriesError> {
        let read = |cause| SeriesError::Read {
            path: index.to_path_buf(),
            cause,
        };
        let steps = vtkhdf::read_steps(index).map_err(read)?;
        if !snapshot_directory(index).is_dir() {
            return Err(SeriesError::OneFileLayout(index.to_path_buf()));
        }
        let columns = if steps.is_empty() {
            None
        } else {
            Some(vtkhdf::read_point_array_names(index).map_err(read)?)
        };
        let series = SnapshotSeries {
            index: index.to_path_buf(),
            steps,
            columns,
        };
        series.remove_files_from(series.steps.len())?;
        series.write_series(&series.steps)?;
        Ok(series)
    }

    /// Removes the snapshot files numbered `first` and later, and temporary files.
    fn remove_files_from(&self, first: usize) -> Result<(), SeriesError> {
        let directory = snapshot_directory(&self.index);
        let io = |cause| SeriesError::Io {
            path: directory.clone(),
            cause,
        };
        for entry in std::fs::read_dir(&directory).map_err(io)? {
            let path = entry.map_err(io)?.path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            let number = name
                .strip_suffix(".vtkhdf")
                .filter(|stem| stem.len() == 6)
                .and_then(|stem| stem.parse::<usize>().ok());
            let stale = name.ends_with(".vtkhdf.tmp") || number.is_some_and(|k| k >= first);
            if stale {
                std::fs::remove_file(&path).map_err(io)?;
            }
        }
        for file in [&self.index, &series_file(&self.index)] {
            let temporary = PathBuf::from(format!("{}.tmp", file.display()));
            if temporary.exists() {
                std::fs::remove_file(&temporary).map_err(io)?;
            }
        }
        Ok(())
    }

    /// Appends `snapshot` as the next time step: its file, then the index that lists it,
    /// then the file series. The first snapshot sets the series' point arrays; a later
    /// one must have the same.
    pub fn append(&mut self, snapshot: &Snapshot) -> Result<(), SeriesError> {
        let columns: Vec<ColumnSpec> = snapshot
            .columns
            .iter()
            .map(|(spec, _)| *spec)
            .filter(|spec| spec.name != "points")
            .collect();
        let mut names: Vec<String> = columns.iter().map(|c| c.name.to_string()).collect();
        names.sort();
        if let Some(expected) = &self.columns {
            let mut expected = expected.clone();
            expected.sort();
            if expected != names {
                return Err(SeriesError::Columns {
                    found: names.join(", "),
                    expected: expected.join(", "),
                });
            }
        }
        let parent = self.index.parent().unwrap_or(Path::new(".")).to_path_buf();
        let file = parent.join(snapshot_name(&self.index, self.steps.len()));
        write_atomically(&file, |temporary| {
            vtkhdf::write_snapshot_file(temporary, snapshot, &crate::io::fault::write_point)
                .map_err(|cause| SeriesError::Hdf5 {
                    path: file.clone(),
                    cause,
                })
        })?;
        let mut steps = self.steps.clone();
        steps.push(Step {
            time: snapshot.time,
            points: snapshot.len(),
        });
        self.write_index(&steps, &columns)?;
        self.steps = steps;
        self.columns = Some(names);
        self.write_series(&self.steps)
    }

    /// The file names of the first `count` snapshots, relative to the index's directory.
    fn files(&self, count: usize) -> Vec<String> {
        (0..count).map(|k| snapshot_name(&self.index, k)).collect()
    }

    /// Replaces the file series by one of `steps` (the first `steps.len()` snapshots).
    fn write_series(&self, steps: &[Step]) -> Result<(), SeriesError> {
        let path = series_file(&self.index);
        let text = series_text(steps, &self.files(steps.len()));
        write_atomically(&path, |temporary| {
            std::fs::write(temporary, &text).map_err(|cause| SeriesError::Io {
                path: path.clone(),
                cause,
            })?;
            crate::io::fault::write_point("series written");
            Ok(())
        })
    }

    fn write_index(&self, steps: &[Step], columns: &[ColumnSpec]) -> Result<(), SeriesError> {
        let files = self.files(steps.len());
        write_atomically(&self.index, |temporary| {
            vtkhdf::write_index(
                temporary,
                steps,
                &files,
                columns,
                &crate::io::fault::write_point,
            )
            .map_err(|cause| SeriesError::Hdf5 {
                path: self.index.clone(),
                cause,
            })
        })
    }

    /// Number of snapshots in the series.
    pub fn snapshots(&self) -> usize {
        self.steps.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::particles::ColumnKind;

    fn snapshot(time: f64, n: usize) -> Snapshot {
        let spec = |name, components, kind| ColumnSpec {
            name,
            components,
            kind,
            restored: true,
        };
        let points: Vec<f64> = (0..3 * n).map(|k| time + k as f64).collect();
        let velocity: Vec<f64> = (0..3 * n).map(|k| -time * k as f64).collect();
        let id: Vec<f64> = (0..n).map(|k| k as f64).collect();
        Snapshot {
            time,
            columns: vec![
                (spec("points", 3, ColumnKind::F64), points),
                (spec("velocity", 3, ColumnKind::F64), velocity),
                (spec("id", 1, ColumnKind::I64), id),
            ],
        }
    }

    fn read<T: hdf5::H5Type>(index: &Path, name: &str) -> Vec<T> {
        hdf5::File::open(index)
            .unwrap()
            .dataset(&format!("VTKHDF/{name}"))
            .unwrap()
            .read_raw()
            .unwrap()
    }

    /// The (file, time) entries of a ParaView file series.
    fn read_series(path: &Path) -> Vec<(String, f64)> {
        let text = std::fs::read_to_string(path).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(json["file-series-version"], "1.0");
        let files = json["files"].as_array().unwrap();
        // The times read exactly (serde_json's parse of a float is not always), from
        // the writer's one file a line.
        let lines = text.lines().filter(|line| line.contains("\"time\":"));
        let times = lines.map(|line| {
            let (_, time) = line.split_once("\"time\":").unwrap();
            time.trim_end_matches([',', '}']).parse::<f64>().unwrap()
        });
        let names = files
            .iter()
            .map(|f| f["name"].as_str().unwrap().to_string());
        let entries: Vec<(String, f64)> = names.zip(times).collect();
        assert_eq!(entries.len(), files.len());
        entries
    }

    fn entries(times: &[f64]) -> Vec<(String, f64)> {
        let name = |k| format!("particles/{k:06}.vtkhdf");
        times
            .iter()
            .enumerate()
            .map(|(k, t)| (name(k), *t))
            .collect()
    }

    #[test]
    fn the_file_series_lists_every_snapshot_file_with_its_exact_time() {
        let dir = tempfile::tempdir().unwrap();
        let index = dir.path().join("particles.vtkhdf");
        let series_path = dir.path().join("particles.hdf.series");
        assert_eq!(series_file(&index), series_path);
        let mut series = SnapshotSeries::create(&index).unwrap();
        assert_eq!(read_series(&series_path), []);
        // Times that print long: the shortest text that reads back to the same f64.
        let times = [0.0, 0.1 + 0.2, 1.0 / 3.0, 1e-300, 12.5];
        for (k, time) in times.into_iter().enumerate() {
            series.append(&snapshot(time, 2)).unwrap();
            assert_eq!(read_series(&series_path), entries(&times[..=k]));
        }
        let text = std::fs::read_to_string(&series_path).unwrap();
        assert!(text.contains("\"time\":0.30000000000000004}"), "{text}");
        assert_eq!(text.lines().count(), 5 + times.len(), "{text}");
        for (name, _) in read_series(&series_path) {
            assert!(dir.path().join(name).is_file());
        }
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|name| name.ends_with(".tmp"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }

    #[test]
    fn reopening_rewrites_the_file_series_from_the_index() {
        let dir = tempfile::tempdir().unwrap();
        let index = dir.path().join("particles.vtkhdf");
        let series_path = series_file(&index);
        let mut series = SnapshotSeries::create(&index).unwrap();
        series.append(&snapshot(0.0, 3)).unwrap();
        series.append(&snapshot(0.5, 3)).unwrap();
        // A kill after the index's rename, before the series' (it lags one snapshot),
        // inside the series' next write, or a directory copied without it.
        for damage in ["lagging", "torn", "missing"] {
            match damage {
                "lagging" => std::fs::write(&series_path, series_text(&[], &[])).unwrap(),
                "torn" => {
                    std::fs::write(dir.path().join("particles.hdf.series.tmp"), b"{").unwrap()
                }
                _ => std::fs::remove_file(&series_path).unwrap(),
            }
            let series = SnapshotSeries::open(&index).unwrap();
            assert_eq!(series.snapshots(), 2);
            assert_eq!(read_series(&series_path), entries(&[0.0, 0.5]), "{damage}");
            assert!(!dir.path().join("particles.hdf.series.tmp").exists());
        }
        // A new series in the same place lists none.
        SnapshotSeries::create(&index).unwrap();
        assert_eq!(read_series(&series_path), []);
    }

    #[test]
    fn the_index_reads_as_one_time_series_from_anywhere() {
        let dir = tempfile::tempdir().unwrap();
        let index = dir.path().join("particles.vtkhdf");
        let mut series = SnapshotSeries::create(&index).unwrap();
        assert_eq!(vtkhdf::read_steps(&index).unwrap(), []);
        for (k, time) in [0.0, 0.5, 1.0].into_iter().enumerate() {
            series.append(&snapshot(time, 4)).unwrap();
            assert_eq!(series.snapshots(), k + 1);
        }
        // Read through the virtual datasets, from another working directory.
        let moved = tempfile::tempdir().unwrap();
        let inside = moved.path().join("run");
        std::fs::rename(dir.path(), &inside).unwrap();
        let index = inside.join("particles.vtkhdf");
        let times: Vec<f64> = read(&index, "Steps/Values");
        assert_eq!(times, [0.0, 0.5, 1.0]);
        let offsets: Vec<i64> = read(&index, "Steps/PointOffsets");
        assert_eq!(offsets, [0, 4, 8]);
        let velocity: Vec<f64> = read(&index, "PointData/velocity");
        let expected: Vec<f64> = [0.0, 0.5, 1.0]
            .iter()
            .flat_map(|time| snapshot(*time, 4).columns[1].1.clone())
            .collect();
        assert_eq!(velocity, expected);
        let ids: Vec<i64> = read(&index, "PointData/id");
        assert_eq!(ids, [0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3]);
        let cell_offsets: Vec<i64> = read(&index, "Offsets");
        assert_eq!(cell_offsets.len(), 15);
        let last = last_snapshot_file(&index).unwrap().unwrap();
        assert!(last.ends_with("particles/000002.vtkhdf"));
        let columns = snapshot(1.0, 4)
            .columns
            .iter()
            .map(|c| c.0)
            .collect::<Vec<_>>();
        let read_back = vtkhdf::read_last_snapshot(&last, &columns)
            .unwrap()
            .unwrap();
        assert_eq!(read_back.time, 1.0);
        for ((_, got), (_, want)) in read_back.columns.iter().zip(&snapshot(1.0, 4).columns) {
            assert_eq!(got, want);
        }
        let through_index = vtkhdf::read_last_snapshot(&index, &columns)
            .unwrap()
            .unwrap();
        assert_eq!(through_index.columns[1], read_back.columns[1]);
    }

    #[test]
    fn reopening_drops_what_a_cut_short_write_left() {
        let dir = tempfile::tempdir().unwrap();
        let index = dir.path().join("particles.vtkhdf");
        let mut series = SnapshotSeries::create(&index).unwrap();
        series.append(&snapshot(0.0, 3)).unwrap();
        series.append(&snapshot(0.5, 3)).unwrap();
        // A kill after the third snapshot's file was renamed, before the index, and one
        // inside the fourth's.
        let snapshots = dir.path().join("particles");
        std::fs::copy(
            snapshots.join("000001.vtkhdf"),
            snapshots.join("000002.vtkhdf"),
        )
        .unwrap();
        std::fs::write(snapshots.join("000003.vtkhdf.tmp"), b"torn").unwrap();
        std::fs::write(dir.path().join("particles.vtkhdf.tmp"), b"torn").unwrap();
        let mut series = SnapshotSeries::open(&index).unwrap();
        assert_eq!(series.snapshots(), 2);
        let mut left: Vec<String> = std::fs::read_dir(&snapshots)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["000000.vtkhdf", "000001.vtkhdf"]);
        assert!(!dir.path().join("particles.vtkhdf.tmp").exists());
        series.append(&snapshot(1.0, 3)).unwrap();
        let times: Vec<f64> = read(&index, "Steps/Values");
        assert_eq!(times, [0.0, 0.5, 1.0]);
        // A snapshot with other arrays is refused, and the series stays as it was.
        let mut other = snapshot(1.5, 3);
        other.columns.pop();
        assert!(matches!(
            series.append(&other),
            Err(SeriesError::Columns { .. })
        ));
        assert_eq!(vtkhdf::read_steps(&index).unwrap().len(), 3);
        // A new series in the same place starts empty.
        let series = SnapshotSeries::create(&index).unwrap();
        assert_eq!(series.snapshots(), 0);
        assert_eq!(std::fs::read_dir(&snapshots).unwrap().count(), 0);
    }

    #[test]
    fn a_file_of_the_one_file_layout_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let index = dir.path().join("particles.vtkhdf");
        let mut series = SnapshotSeries::create(&index).unwrap();
        series.append(&snapshot(0.0, 3)).unwrap();
        std::fs::remove_dir_all(dir.path().join("particles")).unwrap();
        let error = SnapshotSeries::open(&index).err().unwrap();
        assert!(matches!(error, SeriesError::OneFileLayout(_)), "{error}");
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("particles.vtkhdf");
        std::fs::write(&path, b"old").unwrap();
        let failed = write_atomically(&path, |temporary| {
            std::fs::write(temporary, b"half").unwrap();
            Err(SeriesError::Io {
                path: temporary.to_path_buf(),
                cause: std::io::Error::other("disk full"),
            })
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_atomically(&path, |temporary| {
            std::fs::write(temporary, b"new").map_err(|cause| SeriesError::Io {
                path: temporary.to_path_buf(),
                cause,
            })
        })
        .unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
