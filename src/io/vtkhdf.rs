//! Particle snapshots in VTK's HDF5 format (VTKHDF: an UnstructuredGrid of vertex cells
//! with time steps, as `pyvista` and ParaView read it; the layout is VTK's "VTKHDF File Format"
//! documentation's, version 2.2).
//!
//! Two kinds of file. A *snapshot file* holds one snapshot as a time series of one step,
//! complete on its own. An *index* holds a run's time series: its per-step arrays (times,
//! counts, offsets) are its own, and its point arrays are HDF5 virtual datasets that
//! concatenate the snapshot files' arrays, named relative to the index (HDF5 looks for
//! them beside it), so a reader sees one time series while the bulk data, written once,
//! is never rewritten. [`crate::io::series`] writes both so that no kill can tear a
//! finished snapshot.
//!
//! A snapshot holds every particle field declared with a snapshot column (the whole
//! state a step needs, in f64), so a run can be resumed from it exactly
//! (`isph --resume`).
use crate::physics::particles::{ColumnKind, ColumnSpec};
use hdf5::types::FixedAscii;
use hdf5::{Dataset, File, Group, H5Type};
use ndarray::{s, ArrayView1, ArrayView2};
use std::path::Path;

/// One snapshot, particles sorted by global id: one column per written particle field
/// (see [`crate::physics::particles::Particles::snapshot_columns`]) and the owning rank, each as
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

    /// The point arrays (every column but `points`).
    fn point_data(&self) -> impl Iterator<Item = &(ColumnSpec, Vec<f64>)> {
        self.columns
            .iter()
            .filter(|(spec, _)| spec.name != "points")
    }
}

/// One time step of an index: its time and particle count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub time: f64,
    pub points: usize,
}

/// The bulk arrays of the VTKHDF layout besides the point data: (path under `/VTKHDF`,
/// components, rows beyond the particle count, type).
const TOPOLOGY: [(&str, usize, usize, ColumnKind); 4] = [
    ("Points", 3, 0, ColumnKind::F64),
    ("Types", 1, 0, ColumnKind::U8),
    ("Connectivity", 1, 0, ColumnKind::I64),
    ("Offsets", 1, 1, ColumnKind::I64),
];

/// The `Steps` datasets (one entry per time step) besides `Values` and
/// `PointDataOffsets`.
const STEP_OFFSETS: [&str; 4] = [
    "PointOffsets",
    "CellOffsets",
    "ConnectivityIdOffsets",
    "PartOffsets",
];

fn write_1d<T: H5Type>(group: &Group, name: &str, values: &[T]) -> hdf5::Result<Dataset> {
    group
        .new_dataset_builder()
        .with_data(ArrayView1::from(values))
        .create(name)
}

/// The `/VTKHDF` group with the attributes that make it an UnstructuredGrid.
fn create_root(file: &File) -> hdf5::Result<Group> {
    let root = file.create_group("VTKHDF")?;
    root.new_attr::<i64>()
        .shape(2)
        .create("Version")?
        .write(&[2i64, 2])?;
    let kind = FixedAscii::<16>::from_ascii(b"UnstructuredGrid").expect("ASCII");
    root.new_attr::<FixedAscii<16>>()
        .create("Type")?
        .write_scalar(&kind)?;
    Ok(root)
}

/// The per-step arrays of a time series of `steps` (counts, time values, offsets; every
/// step one part) with the point arrays `names`.
fn write_steps<'a>(
    root: &Group,
    steps: &[Step],
    names: impl Iterator<Item = &'a str>,
) -> hdf5::Result<()> {
    let counts: Vec<i64> = steps.iter().map(|s| s.points as i64).collect();
    for name in ["NumberOfPoints", "NumberOfCells", "NumberOfConnectivityIds"] {
        write_1d(root, name, &counts)?;
    }
    let group = root.create_group("Steps")?;
    group
        .new_attr::<i64>()
        .create("NSteps")?
        .write_scalar(&(steps.len() as i64))?;
    let times: Vec<f64> = steps.iter().map(|s| s.time).collect();
    write_1d(&group, "Values", &times)?;
    let offsets: Vec<i64> = steps
        .iter()
        .scan(0, |before, s| {
            let at = *before;
            *before += s.points as i64;
            Some(at)
        })
        .collect();
    for name in &STEP_OFFSETS[..3] {
        write_1d(&group, name, &offsets)?;
    }
    let parts: Vec<i64> = (0..steps.len() as i64).collect();
    write_1d(&group, STEP_OFFSETS[3], &parts)?;
    write_1d(&group, "NumberOfParts", &vec![1i64; steps.len()])?;
    let data_offsets = group.create_group("PointDataOffsets")?;
    for name in names {
        write_1d(&data_offsets, name, &offsets)?;
    }
    Ok(())
}

/// Writes `values` (f64 words, `spec.components` per row) as the dataset `spec.name` of
/// `group`, in the column's own type.
fn write_column(group: &Group, spec: &ColumnSpec, values: &[f64]) -> hdf5::Result<()> {
    fn write<T: H5Type>(
        group: &Group,
        name: &str,
        width: usize,
        values: Vec<T>,
    ) -> hdf5::Result<()> {
        let builder = group.new_dataset_builder();
        if width == 1 {
            builder.with_data(ArrayView1::from(&values)).create(name)?;
        } else {
            let view =
                ArrayView2::from_shape((values.len() / width, width), &values).expect("whole rows");
            builder.with_data(view).create(name)?;
        }
        Ok(())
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

/// Writes `snapshot` to a new file at `path` (truncating it): one time step, readable on
/// its own. `point` is called between the HDF5 calls, with what was just written (the
/// test hook that kills the writer there: [`crate::io::fault::write_point`]).
pub fn write_snapshot_file(
    path: &Path,
    snapshot: &Snapshot,
    point: &dyn Fn(&str),
) -> hdf5::Result<()> {
    let n = snapshot.len();
    let file = File::create(path)?;
    point("snapshot file created");
    let root = create_root(&file)?;
    let points = snapshot
        .column("points")
        .ok_or_else(|| hdf5::Error::from("a snapshot without points"))?;
    // The topology of TOPOLOGY: one vertex cell per point.
    let spec = ColumnSpec {
        name: "Points",
        components: 3,
        kind: ColumnKind::F64,
        restored: true,
    };
    write_column(&root, &spec, points)?;
    point("Points");
    write_1d(&root, "Types", &vec![1u8; n])?;
    point("Types");
    write_1d(&root, "Connectivity", &(0..n as i64).collect::<Vec<_>>())?;
    point("Connectivity");
    write_1d(&root, "Offsets", &(0..=n as i64).collect::<Vec<_>>())?;
    point("Offsets");
    let data = root.create_group("PointData")?;
    for (spec, values) in snapshot.point_data() {
        write_column(&data, spec, values)?;
        point(spec.name);
    }
    let step = Step {
        time: snapshot.time,
        points: n,
    };
    write_steps(
        &root,
        &[step],
        snapshot.point_data().map(|(spec, _)| spec.name),
    )?;
    point("snapshot steps");
    file.close()?;
    point("snapshot file closed");
    Ok(())
}

/// Writes the index of a time series to a new file at `path` (truncating it): `steps`,
/// the k-th of them held by the snapshot file `files[k]` (a path relative to the index's
/// directory), with the point arrays `columns`. `point` as for [`write_snapshot_file`].
pub fn write_index(
    path: &Path,
    steps: &[Step],
    files: &[String],
    columns: &[ColumnSpec],
    point: &dyn Fn(&str),
) -> hdf5::Result<()> {
    assert_eq!(steps.len(), files.len(), "one file per step");
    let file = File::create(path)?;
    point("index created");
    let root = create_root(&file)?;
    let data = root.create_group("PointData")?;
    let topology = TOPOLOGY.iter().map(|&(name, components, extra, kind)| {
        let spec = ColumnSpec {
            name,
            components,
            kind,
            restored: true,
        };
        (&root, spec, extra, name.to_string())
    });
    let point_data = columns
        .iter()
        .map(|&spec| (&data, spec, 0, format!("PointData/{}", spec.name)));
    for (group, spec, extra, source) in topology.chain(point_data) {
        let concatenation = Concatenation {
            source: format!("VTKHDF/{source}"),
            extra,
            steps,
            files,
        };
        virtual_concatenation(group, &spec, &concatenation)?;
        point(spec.name);
    }
    write_steps(&root, steps, columns.iter().map(|spec| spec.name))?;
    point("index steps");
    file.close()?;
    point("index closed");
    Ok(())
}

/// What a virtual dataset of the index concatenates: the dataset `source` of every
/// snapshot file `files[k]`, `steps[k].points + extra` rows each.
struct Concatenation<'a> {
    source: String,
    extra: usize,
    steps: &'a [Step],
    files: &'a [String],
}

/// The dataset `spec.name` of `group` as the virtual `concatenation`.
fn virtual_concatenation(
    group: &Group,
    spec: &ColumnSpec,
    concatenation: &Concatenation,
) -> hdf5::Result<()> {
    fn build<T: H5Type>(group: &Group, spec: &ColumnSpec, c: &Concatenation) -> hdf5::Result<()> {
        let width = spec.components;
        let total: usize = c.steps.iter().map(|s| s.points + c.extra).sum();
        let mut builder = group.new_dataset::<T>();
        let mut at = 0;
        for (step, file) in c.steps.iter().zip(c.files) {
            let rows = step.points + c.extra;
            if width == 1 {
                builder = builder.virtual_map(file, &c.source, rows, .., total, at..at + rows);
            } else {
                builder = builder.virtual_map(
                    file,
                    &c.source,
                    (rows, width),
                    (.., ..),
                    (total, width),
                    (at..at + rows, ..),
                );
            }
            at += rows;
        }
        if width == 1 {
            builder.shape(total).create(spec.name)?;
        } else {
            builder.shape((total, width)).create(spec.name)?;
        }
        Ok(())
    }
    match spec.kind {
        ColumnKind::F64 => build::<f64>(group, spec, concatenation),
        ColumnKind::I64 => build::<i64>(group, spec, concatenation),
        ColumnKind::I32 => build::<i32>(group, spec, concatenation),
        ColumnKind::U8 => build::<u8>(group, spec, concatenation),
    }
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

/// The time steps of a time series (an index or a snapshot file).
pub fn read_steps(path: &Path) -> hdf5::Result<Vec<Step>> {
    let file = File::open(path)?;
    let root = file.group("VTKHDF")?;
    let steps = root.group("Steps")?;
    let count = steps.attr("NSteps")?.read_scalar::<i64>()? as usize;
    let times = read_range::<f64>(&steps, "Values", 0..count)?;
    let points = read_range::<i64>(&root, "NumberOfPoints", 0..count)?;
    Ok(times
        .into_iter()
        .zip(points)
        .map(|(time, points)| Step {
            time,
            points: points as usize,
        })
        .collect())
}

/// The names of the point arrays of a time series.
pub fn read_point_array_names(path: &Path) -> hdf5::Result<Vec<String>> {
    File::open(path)?.group("VTKHDF/PointData")?.member_names()
}

/// Reads the columns `columns` (and `points`) of the last snapshot of a time series (an
/// index, a snapshot file or `blowup.vtkhdf`; `None` if it holds none).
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
