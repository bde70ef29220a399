//! The far-field wall (`domain.wall = "far_field"`): its dummies carry, and move with,
//! the unbounded plane's field of the flow's vorticity, and a resumed run takes the same
//! wall.
use crate::common::*;
use crate::resume_and_stop::whole_and_resumed_runs;
use std::path::Path;

/// Snapshot `index`'s positions, velocities, vorticity and boundary flags, in file order.
struct Snapshot {
    position: Vec<[f64; 2]>,
    velocity: Vec<[f64; 2]>,
    vorticity: Vec<f64>,
    volume: Vec<f64>,
    boundary: Vec<bool>,
}

fn snapshot(dir: &Path, index: usize) -> Snapshot {
    let counts: Vec<i64> = read_dataset(dir, "NumberOfPoints");
    let offsets: Vec<i64> = read_dataset(dir, "Steps/PointOffsets");
    let range = offsets[index] as usize..(offsets[index] + counts[index]) as usize;
    let pairs = |name: &str| -> Vec<[f64; 2]> {
        let values: Vec<f64> = read_dataset(dir, name);
        range
            .clone()
            .map(|i| [values[3 * i], values[3 * i + 1]])
            .collect()
    };
    let scalars = |name: &str| -> Vec<f64> {
        let values: Vec<f64> = read_dataset(dir, name);
        values[range.clone()].to_vec()
    };
    let boundary: Vec<u8> = read_dataset(dir, "PointData/boundary");
    let (mass, density) = (scalars("PointData/mass"), scalars("PointData/density"));
    Snapshot {
        position: pairs("Points"),
        velocity: pairs("PointData/velocity"),
        vorticity: scalars("PointData/vorticity"),
        volume: mass.iter().zip(&density).map(|(m, rho)| m / rho).collect(),
        boundary: boundary[range.clone()].iter().map(|&b| b != 0).collect(),
    }
}

/// The Biot-Savart law summed directly over the snapshot's fluid particles within
/// r < 15: the velocity the flow's vorticity induces at `x` in the unbounded plane.
fn biot_savart(snapshot: &Snapshot, [x, y]: [f64; 2]) -> [f64; 2] {
    (0..snapshot.position.len())
        .filter(|&j| {
            !snapshot.boundary[j] && snapshot.position[j][0].hypot(snapshot.position[j][1]) < 15.0
        })
        .fold([0.0, 0.0], |[u, v], j| {
            let [xj, yj] = snapshot.position[j];
            let (dx, dy) = (x - xj, y - yj);
            let circulation = snapshot.vorticity[j] * snapshot.volume[j];
            let factor = circulation / (2.0 * std::f64::consts::PI * (dx * dx + dy * dy));
            [u - factor * dy, v + factor * dx]
        })
}

#[test]
fn the_far_field_wall_carries_the_dipoles_field_and_moves_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let wall = ["domain.wall=far_field", "domain.rings=48"];
    run_case(
        2,
        "lamb_oseen_dipole.toml",
        dir.path(),
        &[&wall[..], &["time.end=2", "output.interval=2"]].concat(),
    );
    // The wall of the last step (that of the vorticity at its start, one step before
    // t = 2) against the direct Biot-Savart sum of the vorticity written at t = 2.
    let (start, end) = (snapshot(dir.path(), 0), snapshot(dir.path(), 1));
    let mut largest = (0.0f64, 0.0f64, 0.0f64);
    for i in (0..end.boundary.len()).filter(|&i| end.boundary[i]) {
        let expected = biot_savart(&end, end.position[i]);
        let [u, v] = end.velocity[i];
        let error = (u - expected[0]).hypot(v - expected[1]);
        let [x0, y0] = start.position[i];
        let moved = (end.position[i][0] - x0).hypot(end.position[i][1] - y0);
        largest = (
            largest.0.max(error),
            largest.1.max(expected[0].hypot(expected[1])),
            largest.2.max(moved),
        );
    }
    let (error, speed, moved) = largest;
    eprintln!("far-field wall: error {error:e} of {speed:e}, moved {moved:e}");
    // |v| ≈ 2μ/(2πR²) ≈ 0.005 at R = 20, so the dummies move ≈ 0.01 by t = 2.
    assert!(speed > 0.003 && speed < 0.01, "{speed}");
    // Measured 0.347% of the wall's largest speed (1.83e-5 of 5.28e-3): what the one-step
    // lag and the series' truncation leave. Bound 5% above.
    assert!(error < 0.00365 * speed, "{error} against {speed}");
    assert!(moved > 1.2 * speed && moved < 2.4 * speed, "{moved}");
}

#[test]
fn a_resumed_far_field_run_takes_the_same_wall() {
    let wall = ["domain.wall=far_field"];
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole.toml", 1, 48, 1.0, &wall);
    assert!(dv == 0.0 && dp == 0.0, "ISPH, 1 rank: {dv:e}, {dp:e}");
    let (dv, dp) = whole_and_resumed_runs("lamb_oseen_dipole_wcsph.toml", 1, 32, 0.4, &wall);
    assert!(dv == 0.0 && dp == 0.0, "WCSPH, 1 rank: {dv:e}, {dp:e}");
}
