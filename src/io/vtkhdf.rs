//! Particle snapshots as one VTKHDF file (VTK's HDF5 format), an UnstructuredGrid of
//! vertex cells with one time step per snapshot, as `pyvista.read()` and ParaView read it
//! (layout: `shared/notes/vtkhdf.md`).
//!
//! Written by rank 0 from gathered particles: every dataset is chunked and resizable, a
//! snapshot appends to each, and the file is flushed after it, so a crash loses no
//! finished snapshot. `Steps/NSteps` is written last: a snapshot cut short by a crash is
//! not counted, and [`VtkHdfWriter::open`] trims its rows before appending again.
//! A snapshot holds the whole state a step needs (f64 positions, velocities, density,
//! pressure, mass, the last step's accelerations and density rates), so a run can be
//! resumed from it exactly (`isph --resume`).
use hdf5::types::FixedAscii;
use hdf5::{Dataset, File, Group, H5Type, SimpleExtents};
use ndarray::{s, ArrayView1, ArrayView2};
use std::path::Path;

/// Rows per chunk of the appended datasets.
const CHUNK_ROWS: usize = 8192;

/// One snapshot, particles sorted by global id.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    pub time: f64,
    /// x, y, z per particle (z = 0 in 2D).
    pub points: Vec<[f64; 3]>,
    /// Velocity, 3 components (v_z = 0 in 2D).
    pub velocity: Vec<[f64; 3]>,
    pub pressure: Vec<f64>,
    pub density: Vec<f64>,
    pub mass: Vec<f64>,
    /// dv/dt of the step that led here, 3 components.
    pub acceleration: Vec<[f64; 3]>,
    /// dρ/dt of the step that led here (WCSPH; 0 in ISPH).
    pub density_rate: Vec<f64>,
    /// 0 fluid, 1 fixed dummy boundary particle.
    pub boundary: Vec<u8>,
    pub id: Vec<i64>,
    /// Owning MPI rank.
    pub rank: Vec<i32>,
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

fn append_rows<T: H5Type + Copy>(group: &Group, name: &str, rows: &[[T; 3]]) -> hdf5::Result<()> {
    let dataset = group.dataset(name)?;
    let old = dataset.shape()[0];
    let new = old + rows.len();
    dataset.resize([new, 3])?;
    let flat: Vec<T> = rows.iter().flat_map(|row| row.iter().cloned()).collect();
    let view = ArrayView2::from_shape((rows.len(), 3), &flat).expect("rows of 3");
    dataset.write_slice(view, s![old..new, ..])
}

/// Point arrays written for every particle: (name, components).
const POINT_ARRAYS: [(&str, usize); 9] = [
    ("velocity", 3),
    ("pressure", 1),
    ("density", 1),
    ("mass", 1),
    ("acceleration", 3),
    ("density_rate", 1),
    ("boundary", 1),
    ("id", 1),
    ("rank", 1),
];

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

fn read_rows<T: H5Type + Copy + Default>(
    group: &Group,
    name: &str,
    range: std::ops::Range<usize>,
) -> hdf5::Result<Vec<[T; 3]>> {
    let values = group.dataset(name)?.read_slice_2d::<T, _>(s![range, ..])?;
    Ok(values
        .rows()
        .into_iter()
        .map(|row| [row[0], row[1], row[2]])
        .collect())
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

/// Reads the last complete snapshot of a file written by [`VtkHdfWriter`] (`None` if it
/// holds none).
pub fn read_last_snapshot(path: &Path) -> hdf5::Result<Option<Snapshot>> {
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
    Ok(Some(Snapshot {
        time,
        points: read_rows(&root, "Points", points.clone())?,
        velocity: read_rows(&data, "velocity", points.clone())?,
        pressure: read_range(&data, "pressure", points.clone())?,
        density: read_range(&data, "density", points.clone())?,
        mass: read_range(&data, "mass", points.clone())?,
        acceleration: read_rows(&data, "acceleration", points.clone())?,
        density_rate: read_range(&data, "density_rate", points.clone())?,
        boundary: read_range(&data, "boundary", points.clone())?,
        id: read_range(&data, "id", points.clone())?,
        rank: read_range(&data, "rank", points)?,
    }))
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
        let point_data = root.create_group("PointData")?;
        appendable::<f64>(&point_data, "velocity", 3)?;
        appendable::<f64>(&point_data, "pressure", 1)?;
        appendable::<f64>(&point_data, "density", 1)?;
        appendable::<f64>(&point_data, "mass", 1)?;
        appendable::<f64>(&point_data, "acceleration", 3)?;
        appendable::<f64>(&point_data, "density_rate", 1)?;
        appendable::<u8>(&point_data, "boundary", 1)?;
        appendable::<i64>(&point_data, "id", 1)?;
        appendable::<i32>(&point_data, "rank", 1)?;
        let steps = root.create_group("Steps")?;
        steps
            .new_attr::<i64>()
            .create("NSteps")?
            .write_scalar(&0i64)?;
        appendable::<f64>(&steps, STEP_ARRAYS[0], 1)?;
        for name in &STEP_ARRAYS[1..] {
            appendable::<i64>(&steps, name, 1)?;
        }
        let offsets = steps.create_group("PointDataOffsets")?;
        for (name, _) in POINT_ARRAYS {
            appendable::<i64>(&offsets, name, 1)?;
        }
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
        for (name, _) in POINT_ARRAYS {
            truncate(&data.dataset(name)?, rows)?;
            truncate(&offsets.dataset(name)?, snapshots)?;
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
    pub fn append(&mut self, snapshot: &Snapshot) -> hdf5::Result<()> {
        let n = snapshot.points.len();
        let n_i64 = n as i64;
        let root = &self.root;
        let before = self.points_before;
        // Topology: one vertex cell per point; offsets restart for every part.
        append(root, "NumberOfPoints", &[n_i64])?;
        append(root, "NumberOfCells", &[n_i64])?;
        append(root, "NumberOfConnectivityIds", &[n_i64])?;
        append_rows(root, "Points", &snapshot.points)?;
        append(root, "Types", &vec![1u8; n])?;
        let connectivity: Vec<i64> = (0..n_i64).collect();
        append(root, "Connectivity", &connectivity)?;
        let offsets: Vec<i64> = (0..=n_i64).collect();
        append(root, "Offsets", &offsets)?;
        let data = root.group("PointData")?;
        append_rows(&data, "velocity", &snapshot.velocity)?;
        append(&data, "pressure", &snapshot.pressure)?;
        append(&data, "density", &snapshot.density)?;
        append(&data, "mass", &snapshot.mass)?;
        append_rows(&data, "acceleration", &snapshot.acceleration)?;
        append(&data, "density_rate", &snapshot.density_rate)?;
        append(&data, "boundary", &snapshot.boundary)?;
        append(&data, "id", &snapshot.id)?;
        append(&data, "rank", &snapshot.rank)?;
        // Time-step bookkeeping.
        let steps = &self.steps;
        let index = self.snapshots as i64;
        append(steps, "Values", &[snapshot.time])?;
        append(steps, "PartOffsets", &[index])?;
        append(steps, "NumberOfParts", &[1i64])?;
        append(steps, "PointOffsets", &[before])?;
        append(steps, "CellOffsets", &[before])?;
        append(steps, "ConnectivityIdOffsets", &[before])?;
        let offsets = steps.group("PointDataOffsets")?;
        for (name, _) in POINT_ARRAYS {
            append(&offsets, name, &[before])?;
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
