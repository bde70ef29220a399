//! The guard rail of a restructuring: short runs that together take every code path of a
//! step (ISPH with the paper's settings; the fast settings with the Crank-Nicolson
//! viscous step, the filtered increment, BoomerAMG reused over steps; the null-space
//! reference with the corrected gradient and the density-invariance source; the
//! far-field wall; WCSPH as the paper has it and with every option of its own; the
//! Batchelor dipole with shifting), each at nr = 63 on 2 ranks for a few steps, give
//! the `diagnostics.csv` recorded in `tests/golden/` to round-off.
//!
//! The recorded files are the program's own output, on purpose: this test proves that a
//! change of structure changed no number, not that the numbers are right (the accuracy
//! tests do that against exact and reference solutions). A change that is meant to move
//! the numbers records them again, with `ISPH_RECORD_GOLDEN=1 cargo test --release
//! unchanged` (or `ISPH_RECORD_GOLDEN=wcsph_paper,wcsph_options` for those runs only),
//! and says why in its commit.
use crate::common::*;
use std::path::{Path, PathBuf};

/// (name, case file, overrides): nr = 63 and a few steps each.
const RUNS: &[(&str, &str, &[&str])] = &[
    (
        "isph_paper",
        "lamb_oseen_dipole.toml",
        &["time.end=1", "output.interval=0.5"],
    ),
    (
        "isph_fast_crank_nicolson",
        "lamb_oseen_dipole_nr590_fast.toml",
        &["time.end=1.5", "output.interval=0.75"],
    ),
    (
        "isph_nullspace_corrected_relaxed",
        "lamb_oseen_dipole_nr186.toml",
        &[
            "time.end=1",
            "output.interval=0.5",
            "isph.gradient=corrected",
            "isph.density_relaxation=0.1",
            "sph.shifting=fickian",
        ],
    ),
    (
        "isph_far_field",
        "lamb_oseen_dipole_far_field.toml",
        &["time.end=1", "output.interval=0.5"],
    ),
    (
        "wcsph_paper",
        "lamb_oseen_dipole_wcsph.toml",
        &["time.end=0.1", "output.interval=0.05"],
    ),
    (
        "wcsph_options",
        "lamb_oseen_dipole_wcsph.toml",
        &[
            "time.end=0.1",
            "output.interval=0.05",
            "wcsph.start=balanced",
            "wcsph.density_diffusion=0.1",
            "wcsph.artificial_stress=0.2",
            "wcsph.pressure_gradient=tensile_control",
            "sph.shifting=fickian",
            "sph.viscosity=monaghan_cleary",
        ],
    ),
    (
        "batchelor_shifted",
        "batchelor_dipole_nr126.toml",
        &[
            "time.end=1",
            "output.interval=0.5",
            "isph.time_integration=first_order",
            "sph.shifting_coefficient=2",
        ],
    ),
    (
        "batchelor_leapfrog",
        "batchelor_dipole_nr126.toml",
        &["time.end=1", "output.interval=0.5"],
    ),
];

/// Columns that measure the machine, not the flow.
const TIMING: &[&str] = &[
    "setup_seconds",
    "solve_seconds",
    "step_seconds",
    "elapsed_seconds",
];

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(format!("{name}.csv"))
}

/// The flow columns of a diagnostics file: header and rows of text fields.
fn flow_columns(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&k| !TIMING.contains(&header[k]))
        .collect();
    let rows = lines
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            keep.iter().map(|&k| fields[k].to_string()).collect()
        })
        .collect();
    (keep.iter().map(|&k| header[k].to_string()).collect(), rows)
}

/// The solves' final residuals: the last digits of a converged solve, so round-off
/// itself. A change of the order of a sum (a kernel value computed as V·(cG) for (V·G)·c)
/// moves those at 1e-14 by a few per cent, and leaves the fields to 1e-15.
const RESIDUALS: &[&str] = &["ksp_residual", "true_residual"];

/// The centroids: lengths that start at 0 by the dipole's symmetry (y_c, y_V) and grow
/// from it, so that early on round-off of the disc's size (R = 20, 1e-16 relative) is
/// much more than 1e-10 of them.
const POSITIONS: &[&str] = &["x_c", "y_c", "y_v"];

/// Equal to round-off: the same text, or numbers within 1e-10 of each other relative to
/// the larger (NaN equal to NaN), a centroid also within 1e-13 (absolute); a residual
/// within 10%.
fn same(column: &str, recorded: &str, now: &str) -> bool {
    if recorded == now {
        return true;
    }
    let tolerance = if RESIDUALS.contains(&column) {
        0.1
    } else {
        1e-10
    };
    let floor = if POSITIONS.contains(&column) {
        1e-13
    } else {
        1e-300
    };
    match (recorded.parse::<f64>(), now.parse::<f64>()) {
        (Ok(a), Ok(b)) => {
            (a.is_nan() && b.is_nan()) || (a - b).abs() <= tolerance * a.abs().max(b.abs()) + floor
        }
        _ => false,
    }
}

#[test]
fn the_short_runs_of_every_code_path_give_the_recorded_diagnostics() {
    // "1" records every run, a comma-separated list of names those runs.
    let record = std::env::var("ISPH_RECORD_GOLDEN").ok();
    let recording = |name: &str| {
        record
            .as_deref()
            .is_some_and(|names| names == "1" || names.split(',').any(|n| n == name))
    };
    let mut failures = Vec::new();
    for (name, case_file, overrides) in RUNS {
        let dir = tempfile::tempdir().unwrap();
        let mut all = vec!["domain.rings=63"];
        all.extend_from_slice(overrides);
        run_case(2, case_file, dir.path(), &all);
        let text = std::fs::read_to_string(dir.path().join("diagnostics.csv")).unwrap();
        if recording(name) {
            std::fs::create_dir_all(golden(name).parent().unwrap()).unwrap();
            std::fs::write(golden(name), &text).unwrap();
            continue;
        }
        let recorded = std::fs::read_to_string(golden(name))
            .unwrap_or_else(|e| panic!("{}: {e}", golden(name).display()));
        let (header, rows) = flow_columns(&recorded);
        let (header_now, rows_now) = flow_columns(&text);
        // The recorded columns, by name (a column added since is not in the record).
        let at: Vec<usize> = header
            .iter()
            .map(|column| {
                header_now
                    .iter()
                    .position(|now| now == column)
                    .unwrap_or_else(|| panic!("{name}: the column {column} is gone"))
            })
            .collect();
        let rows_now: Vec<Vec<String>> = rows_now
            .iter()
            .map(|row| at.iter().map(|&k| row[k].clone()).collect())
            .collect();
        if rows.len() != rows_now.len() {
            failures.push(format!(
                "{name}: {} lines, recorded {}",
                rows_now.len(),
                rows.len()
            ));
            continue;
        }
        for (line, (row, row_now)) in rows.iter().zip(&rows_now).enumerate() {
            for (column, (a, b)) in header.iter().zip(row.iter().zip(row_now)) {
                if !same(column, a, b) {
                    failures.push(format!(
                        "{name} line {}: {column} {b}, recorded {a}",
                        line + 2
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
