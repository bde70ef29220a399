//! The case keys and PETSc options of the previous release, read for one more with a
//! warning line each, and the options prefix of each solver object: `-pressure_`,
//! `-viscous_`, `-balanced_start_` reach their own solver and nothing else.
use crate::common::*;

/// `cases/lamb_oseen_dipole_nr590_fast.toml` as the previous release wrote it: the
/// viscous step and the projection under `[time]`, the pressure solver as `[solver]`.
const PREVIOUS_RELEASE: &str = r#"
name = "previous"
scheme = "isph"
[flow]
kind = "lamb_oseen_dipole"
[domain]
rings = 30
[time]
end = 0.6
cfl = 0.21
viscosity = "crank_nicolson"
projection = "incremental_filtered"
[solver]
pc = "hypre"
rtol = 1e-8
initial_guess = "previous"
residual_norm = "unpreconditioned"
[output]
interval = 0.3
"#;

const NEW_FORM: &str = r#"
name = "previous"
scheme = "isph"
[flow]
kind = "lamb_oseen_dipole"
[domain]
rings = 30
[time]
end = 0.6
cfl = 0.21
[isph]
viscous_step = "crank_nicolson"
projection = "incremental_filtered"
[isph.pressure_solver]
pc = "hypre"
rtol = 1e-8
initial_guess = "previous"
residual_norm = "unpreconditioned"
[output]
interval = 0.3
"#;

fn warnings(output: &std::process::Output) -> Vec<String> {
    // The small runs here are coarse enough (nr = 32) that their own dissipation
    // outgrows the viscous one, which a run rightly warns about; that line is not about
    // the options.
    stderr(output)
        .lines()
        .filter(|line| line.contains("warn:") && !line.contains("the scheme itself has removed"))
        .map(str::to_string)
        .collect()
}

#[test]
fn a_case_of_the_previous_release_runs_as_its_new_form_with_one_warning_per_key() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = (dir.path().join("old.toml"), dir.path().join("new.toml"));
    std::fs::write(&old, PREVIOUS_RELEASE).unwrap();
    std::fs::write(&new, NEW_FORM).unwrap();
    let run = |case: &std::path::Path, out: &str| {
        let out = dir.path().join(out);
        let output = isph(1, &[case.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        assert_success(&output);
        (out, output)
    };
    let (old_out, old_output) = run(&old, "old");
    let (new_out, new_output) = run(&new, "new");
    let lines = warnings(&old_output);
    for (old_key, new_key) in [
        ("time.viscosity", "isph.viscous_step"),
        ("time.projection", "isph.projection"),
        ("solver.pc", "isph.pressure_solver.pc"),
        ("solver.rtol", "isph.pressure_solver.rtol"),
        ("solver.initial_guess", "isph.pressure_solver.initial_guess"),
        ("solver.residual_norm", "isph.pressure_solver.residual_norm"),
    ] {
        let line = format!("{old_key} is now {new_key}");
        assert_eq!(
            lines.iter().filter(|l| l.ends_with(&line)).count(),
            1,
            "{line}: {lines:?}"
        );
    }
    assert_eq!(lines.len(), 6, "{lines:?}");
    assert!(warnings(&new_output).is_empty(), "{}", stderr(&new_output));
    // The same run, and the case it writes is in the new form.
    let columns = ["vmax", "kinetic_energy", "ksp_iterations"];
    for column in columns {
        assert_eq!(
            diagnostics(&old_out, column),
            diagnostics(&new_out, column),
            "{column}"
        );
    }
    let written = std::fs::read_to_string(old_out.join("case.toml")).unwrap();
    assert!(
        written.contains("[isph.pressure_solver]")
            && written.contains("viscous_step = \"crank_nicolson\"")
            && !written.contains("[solver]"),
        "{written}"
    );
    // --check prints the resolved configuration in the new form too.
    let check = isph(1, &[old.to_str().unwrap(), "--check"]);
    assert_success(&check);
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(
        text.contains("[isph.pressure_solver]") && !text.contains("[solver]"),
        "{text}"
    );
    // A key under both names is refused, naming both.
    let both = dir.path().join("both.toml");
    std::fs::write(&both, format!("{NEW_FORM}\n[solver]\npc = \"icc\"\n")).unwrap();
    let refused = isph(1, &[both.to_str().unwrap(), "--check"]);
    let text = stderr(&refused);
    assert!(
        !refused.status.success()
            && text.contains("`solver.pc`")
            && text.contains("isph.pressure_solver.pc too"),
        "{text}"
    );
}

#[test]
fn each_solver_reads_its_own_prefix_and_unprefixed_options_reach_the_pressure_solver() {
    // Unprefixed: the pressure solver's, named in a warning with its prefixed form.
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(1, dir.path(), &["--", "-pc_type", "jacobi"]);
    assert_success(&output);
    let lines = warnings(&output);
    assert!(
        lines.len() == 1 && lines[0].contains("-pc_type is now -pressure_pc_type"),
        "{lines:?}"
    );
    assert_eq!(summary(dir.path())["preconditioner"], "jacobi");
    // Prefixed: the same, without a warning.
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(1, dir.path(), &["--", "-pressure_pc_type", "jacobi"]);
    assert_success(&output);
    assert!(warnings(&output).is_empty(), "{}", stderr(&output));
    assert_eq!(summary(dir.path())["preconditioner"], "jacobi");
    // The viscous solver's options do not reach the pressure solver: with the explicit
    // viscous step nothing reads them, and a warning says so.
    let dir = tempfile::tempdir().unwrap();
    let output = small_dipole(1, dir.path(), &["--", "-viscous_pc_type", "none"]);
    assert_success(&output);
    let lines = warnings(&output);
    assert!(
        lines.len() == 1 && lines[0].contains("-viscous_pc_type none was never used"),
        "{lines:?}"
    );
    assert_eq!(summary(dir.path())["preconditioner"], "icc");
}

#[test]
fn the_balanced_start_has_a_solver_of_its_own() {
    let start = |petsc: &[&str]| {
        let dir = tempfile::tempdir().unwrap();
        let mut args = vec![
            "--set",
            "scheme=wcsph",
            "--set",
            "wcsph.start=balanced",
            "--set",
            "time.end=0.05",
            "--set",
            "output.interval=0.05",
            "--",
        ];
        args.extend_from_slice(petsc);
        let output = small_dipole(1, dir.path(), &args);
        (dir, output)
    };
    // Its prefix reaches it: one iteration cannot solve its Poisson equation.
    let (_dir, output) = start(&["-balanced_start_ksp_max_it", "1"]);
    let text = stderr(&output);
    assert!(
        !output.status.success() && text.contains("balanced start"),
        "{text}"
    );
    // The pressure solver's does not: the start solves, and the option is never used.
    let (dir, output) = start(&["-pressure_ksp_max_it", "1"]);
    assert_success(&output);
    assert!(
        warnings(&output)
            .iter()
            .any(|l| l.contains("-pressure_ksp_max_it 1 was never used")),
        "{}",
        stderr(&output)
    );
    assert!(summary(dir.path())["balanced_start"]["ksp_iterations"][0].as_u64() > Some(1));
}

/// WCSPH with Takeda's viscous term and no shifting runs (it is the paper's Fig. 3) but
/// says why it goes unstable, and what keeps it stable.
#[test]
fn wcsph_takeda_without_shifting_is_warned_about() {
    let case = case("lamb_oseen_dipole_wcsph.toml");
    let case = case.to_str().unwrap();
    let warned = isph(1, &[case, "--check", "--set", "sph.viscosity=takeda"]);
    assert_success(&warned);
    let stderr = String::from_utf8_lossy(&warned.stderr);
    assert!(
        stderr.contains("sph.viscosity = \"takeda\" in WCSPH without sph.shifting")
            && stderr.contains("sph.shifting = \"fickian\" keeps it stable"),
        "{stderr}"
    );
    for quiet in [
        ["sph.viscosity=takeda", "sph.shifting=fickian"],
        ["sph.viscosity=morris", "sph.shifting=none"],
    ] {
        let output = isph(1, &[case, "--check", "--set", quiet[0], "--set", quiet[1]]);
        assert_success(&output);
        assert!(!String::from_utf8_lossy(&output.stderr).contains("takeda"));
    }
}
