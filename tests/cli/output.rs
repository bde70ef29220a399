//! Output files: snapshot times.
use crate::common::*;

#[test]
fn runs_last_step_reaches_every_snapshot_time() {
    let dir = tempfile::tempdir().unwrap();
    assert_success(&small_dipole(2, dir.path(), &[]));
    let steps: Vec<f64> = read_dataset(dir.path(), "Steps/Values");
    assert_eq!(steps, vec![0.0, 0.4, 0.8]);
}
