//! Particle snapshots as one VTKHDF file (VTK's HDF5 format), an UnstructuredGrid of
//! vertex cells with one time step per snapshot, as `pyvista.read()` and ParaView read it
//! (layout: `shared/notes/vtkhdf.md`).
//!
//! Written by rank 0 from gathered particles: every dataset is chunked and resizable, a
//! snapshot appends to each, and the file is flushed after it, so a crash loses no
//! finished snapshot.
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
const POINT_ARRAYS: [(&str, usize); 6] = [
    ("velocity", 3),
    ("pressure", 1),
    ("density", 1),
    ("boundary", 1),
    ("id", 1),
    ("rank", 1),
];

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
        appendable::<u8>(&point_data, "boundary", 1)?;
        appendable::<i64>(&point_data, "id", 1)?;
        appendable::<i32>(&point_data, "rank", 1)?;
        let steps = root.create_group("Steps")?;
        steps
            .new_attr::<i64>()
            .create("NSteps")?
            .write_scalar(&0i64)?;
        appendable::<f64>(&steps, "Values", 1)?;
        for name in [
            "PartOffsets",
            "NumberOfParts",
            "PointOffsets",
            "CellOffsets",
            "ConnectivityIdOffsets",
        ] {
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
