//! Checking a case (`--check`) and refusing bad input with a one-line error.
use crate::common::*;

#[test]
fn check_prints_the_resolved_configuration() {
    let output = isph(
        1,
        &[case("lamb_oseen_dipole.toml").to_str().unwrap(), "--check"],
    );
    assert_success(&output);
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(text.contains("particles = 50273"), "{text}");
    assert!(
        text.contains("h = 0.211111") && text.contains("estimated dt"),
        "{text}"
    );
    let nr590 = isph(
        1,
        &[
            case("lamb_oseen_dipole.toml").to_str().unwrap(),
            "--check",
            "--set",
            "domain.rings=590",
        ],
    );
    assert!(String::from_utf8_lossy(&nr590.stdout).contains("particles = 1095444"));
}

#[test]
fn bad_input_is_one_line_error_on_every_rank_count() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_string()
    };
    let base = std::fs::read_to_string(case("lamb_oseen_dipole.toml")).unwrap();
    let malformed = write("malformed.toml", "name = \"x\"\nscheme = \n");
    let unknown = write("unknown.toml", &base.replace("rings = 126", "rimgs = 126"));
    let good = case("lamb_oseen_dipole.toml").to_str().unwrap().to_string();
    let blocker = write("not_a_dir", "a file where a directory should be");
    let unwritable = format!("{blocker}/out");
    let scenarios: Vec<(Vec<String>, &str)> = vec![
        (vec![malformed], "line 2"),
        (
            vec![unknown, "--set".into(), "time.end=0.1".into()],
            "rimgs",
        ),
        (
            vec![good.clone(), "--set".into(), "flow.reynolds=-100".into()],
            "flow.reynolds",
        ),
        (
            vec![good.clone(), "--set".into(), "sph.h_over_dx=0.8".into()],
            "sph.h_over_dx",
        ),
        (
            vec![
                good.clone(),
                "--set".into(),
                "isph.pressure_solver.reuse_preconditioner_steps=0".into(),
            ],
            "isph.pressure_solver.reuse_preconditioner_steps",
        ),
        (
            vec![
                good.clone(),
                "--set".into(),
                "isph.pressure_solver.residual_norm=true".into(),
            ],
            "isph.pressure_solver.residual_norm",
        ),
        (
            vec![dir.path().join("missing.toml").to_str().unwrap().into()],
            "cannot read case file",
        ),
        (
            vec![
                good.clone(),
                "--set".into(),
                "domain.rings=10".into(),
                "-o".into(),
                unwritable,
            ],
            "cannot create output directory",
        ),
    ];
    for ranks in [1, 2] {
        for (args, expected) in &scenarios {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let output = isph(ranks, &args);
            let text = stderr(&output);
            assert!(!output.status.success(), "{args:?} succeeded");
            assert!(!text.contains("panicked"), "{args:?} panicked:\n{text}");
            let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
            assert_eq!(errors.len(), 1, "{args:?} on {ranks} ranks:\n{text}");
            assert!(errors[0].contains(expected), "{args:?}: {}", errors[0]);
        }
    }
}

#[test]
fn wcsph_refuses_a_sound_speed_with_mach_above_0_3() {
    let dir = tempfile::tempdir().unwrap();
    let output = isph(
        1,
        &[
            case("lamb_oseen_dipole_wcsph.toml").to_str().unwrap(),
            "-o",
            dir.path().to_str().unwrap(),
            "--set",
            "domain.rings=20",
            "--set",
            "wcsph.sound_speed=1.0",
        ],
    );
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("wcsph.sound_speed"),
        "{}",
        stderr(&output)
    );
}

/// The leapfrog step reflects v* about the divergence-free fields by solving for the
/// pressure itself: an increment has no place in it, and the corrected operators'
/// divergence of their gradient exceeds eq. (9)'s Laplacian on disordered particles,
/// where the reflection amplifies.
#[test]
fn isph_refuses_the_leapfrog_with_an_incremental_projection_or_corrected_operators() {
    for (option, reason) in [
        ("isph.projection=incremental", "pressure itself"),
        ("isph.projection=incremental_filtered", "pressure itself"),
        ("isph.gradient=corrected", "amplif"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let output = small_dipole(
            1,
            dir.path(),
            &["--set", "isph.time_integration=leapfrog", "--set", option],
        );
        assert_eq!(output.status.code(), Some(1), "{option}");
        let text = stderr(&output);
        let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
        assert!(
            errors.len() == 1
                && errors[0].contains("isph.time_integration")
                && errors[0].contains(reason),
            "{option}: {text}"
        );
    }
}

#[test]
fn wcsph_refuses_the_isph_projection_options_with_the_reason() {
    for (option, reason) in [
        ("isph.viscous_step=crank_nicolson", "sound-speed"),
        ("isph.viscous_step=implicit", "sound-speed"),
        ("isph.projection=incremental", "no pressure projection"),
        ("isph.gradient=corrected", "ISPH's projection"),
        ("isph.density_relaxation=0.1", "continuity"),
        ("isph.time_integration=leapfrog", "its own leapfrog"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let output = small_dipole(1, dir.path(), &["--set", "scheme=wcsph", "--set", option]);
        assert_eq!(output.status.code(), Some(1), "{option}");
        let text = stderr(&output);
        let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
        let key = option.split('=').next().unwrap();
        assert!(
            errors.len() == 1 && errors[0].contains(key) && errors[0].contains(reason),
            "{option}: {text}"
        );
    }
}
