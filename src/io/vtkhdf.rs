//! Particle snapshots as one VTKHDF file (VTK's HDF5 format), an UnstructuredGrid of
//! vertex cells with one time step per snapshot, as `pyvista.read()` and ParaView read it
//! (layout: `shared/notes/vtkhdf.md`).
//!
//! Written by rank 0 from gathered particles: every dataset is chunked and resizable, a
//! snapshot appends to each, and the file is flushed after it, so a crash loses no
//! finished snapshot. `Steps/NSteps` is written last: a snapshot cut short by a crash is
//! not counted, and [`VtkHdfWriter::open`] trims its rows before appending again.
//! A snapshot holds every particle field declared with a snapshot column (the whole
//! state a step needs, in f64), so a run can be resumed from it exactly
//! (`isph --resume`).
use crate::particles::{ColumnKind, ColumnSpec};
use hdf5::types::FixedAscii;
use hdf5::{Dataset, File, Group, H5Type, SimpleExtents};
use ndarray::{s, ArrayView1, ArrayView2};
use std::path::Path;

/// Rows per chunk of the appended datasets.
const CHUNK_ROWS: usize = 8192;

/// One snapshot, particles sorted by global id: one column per written particle field
/// (see [`crate::particles::Particles::snapshot_columns`]) and the owning rank, each as
/// f64 values, `components` per particle; the writer stores each in its own type. The
/// column `points` is the VTK `Points` (x, y, z; z = 0 in 2D).
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    pub time: f64,
    pub columns: Vec<(ColumnSpec, Vec<f64>)>,
}

/// The column of each particle's owning MPI rank, added to the particle fields.
pub const RANK_COLUMN: ColumnSpec = ColumnSpec {
    name: "rank",
    components: 1,
    kind: ColumnKind::I32,
    restored: false,
};

impl Snapshot {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.columns
            .first()
            .map_or(0, |(spec, values)| values.len() / spec.components)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values of the column `name`, `components` per particle.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .find(|(spec, _)| spec.name == name)
            .map(|(_, values)| values.as_slice())
    }
}

/// Appends [`Snapshot`]s to a VTKHDF file.
pub struct VtkHdfWriter {
    file: File,
    root: Group,
    steps: Group,
    snapshots: usize,
    points_before: i64,
}

fn appendable<T: H5Type>(group: &Group, name: &str, width: usize) -> hdf5::Result<Dataset> {
    let builder = group.new_dataset::<T>();
    if width == 1 {
        builder
            .chunk(CHUNK_ROWS)
            .shape(SimpleExtents::resizable([0]))
            .create(name)
    } else {
        builder
            .chunk((CHUNK_ROWS, width))
            .shape(SimpleExtents::resizable([0, width]))
            .create(name)
    }
}

fn append<T: H5Type>(group: &Group, name: &str, values: &[T]) -> hdf5::Result<()> {
    let dataset = group.dataset(name)?;
    let old = dataset.shape()[0];
    let new = old + values.len();
    dataset.resize([new])?;
    dataset.write_slice(ArrayView1::from(values), s![old..new])
}

/// Per-snapshot datasets of the `Steps` group (one entry per snapshot).
const STEP_ARRAYS: [&str; 6] = [
    "Values",
    "PartOffsets",
    "NumberOfParts",
    "PointOffsets",
    "CellOffsets",
    "ConnectivityIdOffsets",
];

/// Shrinks a dataset to `rows` rows if it is longer (rows of a snapshot cut short).
fn truncate(dataset: &Dataset, rows: usize) -> hdf5::Result<()> {
    let mut shape = dataset.shape();
    if shape[0] > rows {
        shape[0] = rows;
        dataset.resize(shape)?;
    }
    Ok(())
}

fn read_range<T: H5Type + Clone>(
    group: &Group,
    name: &str,
    range: std::ops::Range<usize>,
) -> hdf5::Result<Vec<T>> {
    Ok(group
        .dataset(name)?
        .read_slice_1d::<T, _>(s![range])?
        .to_vec())
}

/// Reads the columns `columns` (and `points`) of the last complete snapshot of a file
/// written by [`VtkHdfWriter`] (`None` if it holds none).
pub fn read_last_snapshot(path: &Path, columns: &[ColumnSpec]) -> hdf5::Result<Option<Snapshot>> {
    let file = File::open(path)?;
    let root = file.group("VTKHDF")?;
    let steps = root.group("Steps")?;
    let count = steps.attr("NSteps")?.read_scalar::<i64>()? as usize;
    if count == 0 {
        return Ok(None);
    }
    let last = count - 1;
    let time = read_range::<f64>(&steps, "Values", last..count)?[0];
    let start = read_range::<i64>(&steps, "PointOffsets", last..count)?[0] as usize;
    let n = read_range::<i64>(&root, "NumberOfPoints", last..count)?[0] as usize;
    let points = start..start + n;
    let data = root.group("PointData")?;
    let mut snapshot = Snapshot {
        time,
        columns: Vec::new(),
    };
    for spec in columns {
        if spec.name != "points" && !spec.restored && !data.link_exists(spec.name) {
            // A derived column a file written before it existed lacks: recomputed.
            let zeros = vec![0.0; n * spec.components];
            snapshot.columns.push((*spec, zeros));
            continue;
        }
        let dataset = if spec.name == "points" {
            root.dataset("Points")?
        } else {
            data.dataset(spec.name)?
        };
        snapshot
            .columns
            .push((*spec, read_column(&dataset, spec, points.clone())?));
    }
    Ok(Some(snapshot))
}

/// Rows `range` of a column as f64 values.
fn read_column(
    dataset: &Dataset,
    spec: &ColumnSpec,
    range: std::ops::Range<usize>,
) -> hdf5::Result<Vec<f64>> {
    fn read<T: H5Type + Copy>(
        dataset: &Dataset,
        components: usize,
        range: std::ops::Range<usize>,
        convert: impl Fn(T) -> f64,
    ) -> hdf5::Result<Vec<f64>> {
        let values: Vec<T> = if components == 1 {
            dataset.read_slice_1d::<T, _>(s![range])?.to_vec()
        } else {
            dataset
                .read_slice_2d::<T, _>(s![range, ..])?
                .iter()
                .copied()
                .collect()
        };
        Ok(values.into_iter().map(convert).collect())
    }
    match spec.kind {
        ColumnKind::F64 => read::<f64>(dataset, spec.components, range, |v| v),
        ColumnKind::I64 => read::<i64>(dataset, spec.components, range, |v| v as f64),
        ColumnKind::I32 => read::<i32>(dataset, spec.components, range, |v| v as f64),
        ColumnKind::U8 => read::<u8>(dataset, spec.components, range, |v| v as f64),
    }
}

/// Appends a column's values to its dataset in its own type.
fn append_column(group: &Group, spec: &ColumnSpec, values: &[f64]) -> hdf5::Result<()> {
    fn write<T: H5Type + Copy>(
        group: &Group,
        name: &str,
        width: usize,
        values: Vec<T>,
    ) -> hdf5::Result<()> {
        if width == 1 {
            return append(group, name, &values);
        }
        let dataset = group.dataset(name)?;
        let rows = values.len() / width;
        let old = dataset.shape()[0];
        dataset.resize([old + rows, width])?;
        let view = ArrayView2::from_shape((rows, width), &values).expect("whole rows");
        dataset.write_slice(view, s![old..old + rows, ..])
    }
    let (name, width) = (spec.name, spec.components);
    match spec.kind {
        ColumnKind::F64 => write(group, name, width, values.to_vec()),
        ColumnKind::I64 => write(
            group,
            name,
            width,
            values.iter().map(|&v| v as i64).collect(),
        ),
        ColumnKind::I32 => write(
            group,
            name,
            width,
            values.iter().map(|&v| v as i32).collect(),
        ),
        ColumnKind::U8 => write(
            group,
            name,
            width,
            values.iter().map(|&v| v as u8).collect(),
        ),
    }
}

/// Creates the appendable dataset of a column.
fn create_column(group: &Group, spec: &ColumnSpec) -> hdf5::Result<Dataset> {
    let width = spec.components;
    match spec.kind {
        ColumnKind::F64 => appendable::<f64>(group, spec.name, width),
        ColumnKind::I64 => appendable::<i64>(group, spec.name, width),
        ColumnKind::I32 => appendable::<i32>(group, spec.name, width),
        ColumnKind::U8 => appendable::<u8>(group, spec.name, width),
    }
}

impl VtkHdfWriter {
    /// Creates (truncates) the file and writes the empty time-series layout.
    pub fn create(path: &Path) -> hdf5::Result<Self> {
        let file = File::create(path)?;
        let root = file.create_group("VTKHDF")?;
        root.new_attr::<i64>()
            .shape(2)
            .create("Version")?
            .write(&[2i64, 2])?;
        let kind = FixedAscii::<16>::from_ascii(b"UnstructuredGrid").expect("ASCII");
        root.new_attr::<FixedAscii<16>>()
            .create("Type")?
            .write_scalar(&kind)?;
        for name in [
            "NumberOfPoints",
            "NumberOfCells",
            "NumberOfConnectivityIds",
            "Connectivity",
            "Offsets",
        ] {
            appendable::<i64>(&root, name, 1)?;
        }
        appendable::<u8>(&root, "Types", 1)?;
        appendable::<f64>(&root, "Points", 3)?;
        // Its datasets are made by the first snapshot, from its columns.
        root.create_group("PointData")?;
        let steps = root.create_group("Steps")?;
        steps
            .new_attr::<i64>()
            .create("NSteps")?
            .write_scalar(&0i64)?;
        appendable::<f64>(&steps, STEP_ARRAYS[0], 1)?;
        for name in &STEP_ARRAYS[1..] {
            appendable::<i64>(&steps, name, 1)?;
        }
        steps.create_group("PointDataOffsets")?;
        file.flush()?;
        Ok(VtkHdfWriter {
            file,
            root,
            steps,
            snapshots: 0,
            points_before: 0,
        })
    }

    /// Opens a file written by [`VtkHdfWriter::create`] to append further snapshots,
    /// first trimming the rows of a snapshot a crash cut short.
    pub fn open(path: &Path) -> hdf5::Result<Self> {
        let file = File::open_rw(path)?;
        let root = file.group("VTKHDF")?;
        let steps = root.group("Steps")?;
        let snapshots = steps.attr("NSteps")?.read_scalar::<i64>()? as usize;
        let sizes = read_range::<i64>(&root, "NumberOfPoints", 0..snapshots)?;
        let points: i64 = sizes.iter().sum();
        let rows = points as usize;
        for name in ["NumberOfPoints", "NumberOfCells", "NumberOfConnectivityIds"] {
            truncate(&root.dataset(name)?, snapshots)?;
        }
        for name in ["Points", "Types", "Connectivity"] {
            truncate(&root.dataset(name)?, rows)?;
        }
        truncate(&root.dataset("Offsets")?, rows + snapshots)?;
        let data = root.group("PointData")?;
        let offsets = steps.group("PointDataOffsets")?;
        for name in data.member_names()? {
            truncate(&data.dataset(&name)?, rows)?;
            truncate(&offsets.dataset(&name)?, snapshots)?;
        }
        for name in STEP_ARRAYS {
            truncate(&steps.dataset(name)?, snapshots)?;
        }
        file.flush()?;
        Ok(VtkHdfWriter {
            file,
            root,
            steps,
            snapshots,
            points_before: points,
        })
    }

    /// Appends one snapshot as a new time step and flushes the file.
    /// The first snapshot makes the file's point arrays from its columns; a later one
    /// must have the same columns.
    pub fn append(&mut self, snapshot: &Snapshot) -> hdf5::Result<()> {
        let n = snapshot.len();
        let n_i64 = n as i64;
        let root = &self.root;
        let before = self.points_before;
        // Topology: one vertex cell per point; offsets restart for every part.
        append(root, "NumberOfPoints", &[n_i64])?;
        append(root, "NumberOfCells", &[n_i64])?;
        append(root, "NumberOfConnectivityIds", &[n_i64])?;
        let points = snapshot
            .column("points")
            .ok_or_else(|| hdf5::Error::from("a snapshot without points"))?;
        append_column(
            root,
            &ColumnSpec {
                name: "Points",
                components: 3,
                kind: ColumnKind::F64,
                restored: true,
            },
            points,
        )?;
        append(root, "Types", &vec![1u8; n])?;
        let connectivity: Vec<i64> = (0..n_i64).collect();
        append(root, "Connectivity", &connectivity)?;
        let offsets: Vec<i64> = (0..=n_i64).collect();
        append(root, "Offsets", &offsets)?;
        let data = root.group("PointData")?;
        let offsets = self.steps.group("PointDataOffsets")?;
        let arrays: Vec<&(ColumnSpec, Vec<f64>)> = snapshot
            .columns
            .iter()
            .filter(|(spec, _)| spec.name != "points")
            .collect();
        let mut names = data.member_names()?;
        names.sort();
        let mut expected: Vec<String> = arrays.iter().map(|(s, _)| s.name.to_string()).collect();
        expected.sort();
        if self.snapshots == 0 && names.is_empty() {
            for (spec, _) in &arrays {
                create_column(&data, spec)?;
                appendable::<i64>(&offsets, spec.name, 1)?;
            }
        } else if names != expected {
            return Err(hdf5::Error::from(
                format!(
                    "the file's point arrays ({}) are not this run's ({})",
                    names.join(", "),
                    expected.join(", ")
                )
                .as_str(),
            ));
        }
        for (spec, values) in &arrays {
            append_column(&data, spec, values)?;
        }
        // Time-step bookkeeping.
        let steps = &self.steps;
        let index = self.snapshots as i64;
        append(steps, "Values", &[snapshot.time])?;
        append(steps, "PartOffsets", &[index])?;
        append(steps, "NumberOfParts", &[1i64])?;
        append(steps, "PointOffsets", &[before])?;
        append(steps, "CellOffsets", &[before])?;
        append(steps, "ConnectivityIdOffsets", &[before])?;
        for (spec, _) in &arrays {
            append(&offsets, spec.name, &[before])?;
        }
        self.snapshots += 1;
        self.points_before += n_i64;
        steps
            .attr("NSteps")?
            .write_scalar(&(self.snapshots as i64))?;
        self.file.flush()
    }

    /// Number of snapshots written.
    pub fn snapshots(&self) -> usize {
        self.snapshots
    }
}
