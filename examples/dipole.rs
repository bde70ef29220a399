//! A small Lamb-Oseen dipole run through the library, without the command line:
//!
//!     cargo build --release --example dipole
//!     mpirun -n 2 target/release/examples/dipole [OUTPUT_DIR]
//!
//! It reads `cases/lamb_oseen_dipole.toml` at a tenth of its rings to t = 1, writes the
//! run into OUTPUT_DIR (default `out/example_dipole`) and prints the summary.
use isph::case::Case;
use isph::run::{RunOptions, Start};
use mpi::traits::*;
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let universe =
        mpi::initialize().ok_or_else(|| anyhow::anyhow!("MPI could not be initialised"))?;
    let world = universe.world();
    let output = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "out/example_dipole".into());
    let overrides = [
        "domain.rings=30".to_string(),
        "time.end=1".to_string(),
        "output.interval=0.5".to_string(),
        format!("output.dir=\"{output}\""),
    ];
    let case_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/lamb_oseen_dipole.toml");
    let case = Case::load(&case_file, &overrides)?.case;
    let summary = isph::run::run(&case, &RunOptions::new(&universe, &world, Start::Overwrite))?;
    if world.rank() == 0 {
        println!(
            "{}: {} particles, {} steps to t = {} on {} rank(s), {:.2} s; output in {output}",
            summary.case,
            summary.particles,
            summary.steps,
            summary.final_time,
            summary.ranks,
            summary.wall_seconds
        );
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(())
}
