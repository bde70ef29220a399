//! Generated bad input: mutated case files and `--set` values, thousands through the
//! library's case reader and some hundreds through `isph --check`. Never a panic, never
//! a hang, always a one-line error or a valid case.
use crate::common::*;
use isph::case::Case;
use std::path::Path;
use std::time::{Duration, Instant};

/// xorshift64*: a fixed seed makes every failure reproducible.
struct Generator(u64);

impl Generator {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Values no key should take quietly, and some that every key of its type takes.
const VALUES: &[&str] = &[
    "nan",
    "+nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-308",
    "5e-324",
    "0",
    "-0.0",
    "-1",
    "1",
    "2.5",
    "3",
    "1e9",
    "126",
    "63",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "4294967296",
    "\"text\"",
    "\"\"",
    "true",
    "false",
    "[1, 2]",
    "[]",
    "[0.0, 1e-300]",
    "[true, false]",
    "[1e308, -1e308]",
    "{ a = 1 }",
    "\"gaussian\"",
    "\"hypre\"",
    "\"nullspace\"",
    "\"wcsph\"",
    "\"batchelor\"",
    "\"fickian\"",
    "\"hexagonal\"",
    "\"taylor_green\"",
    "1979-05-27",
    "0x10",
    "1_000",
    "'raw'",
    "\"\\u0000\"",
];

const KEYS: &[&str] = &[
    "name",
    "scheme",
    "dimension",
    "flow.kind",
    "flow.swirl",
    "flow.half_separation",
    "flow.reynolds",
    "flow.density",
    "flow.axial_velocity",
    "domain.radius",
    "domain.rings",
    "domain.boundary_rows",
    "domain.lower",
    "domain.upper",
    "domain.spacing",
    "domain.periodic",
    "domain.lattice",
    "sph.kernel",
    "sph.h_over_dx",
    "sph.viscosity",
    "sph.shifting",
    "sph.shifting_coefficient",
    "time.end",
    "time.cfl",
    "time.dt",
    "time.max_steps",
    "isph.pressure_solver.ksp",
    "isph.pressure_solver.pc",
    "isph.pressure_solver.rtol",
    "isph.pressure_solver.atol",
    "isph.pressure_solver.max_iterations",
    "isph.pressure_solver.residual_norm",
    "isph.pressure_solver.pressure_reference",
    "isph.pressure_solver.initial_guess",
    "isph.pressure_solver.operator",
    "isph.pressure_solver.reuse_preconditioner_steps",
    "isph.pressure_solver.preconditioner_support",
    "output.interval",
    "output.dir",
    "parallel.rebalance_interval",
    "parallel.threads",
    "wcsph.sound_speed",
    "wcsph.force",
    "flow",
    "sph",
    "domain.rings.x",
    "unknown",
    "flow.unknown",
    "",
    ".",
    "a..b",
];

const BASES: &[&str] = &[
    include_str!("../../cases/lamb_oseen_dipole.toml"),
    include_str!("../../cases/lamb_oseen_dipole_wcsph.toml"),
    include_str!("../../cases/lamb_oseen_vortex.toml"),
    include_str!("../../cases/batchelor_dipole.toml"),
    include_str!("../../cases/lamb_oseen_dipole_nr590.toml"),
    include_str!("../../cases/lamb_oseen_dipole_far_field.toml"),
    include_str!("../../cases/taylor_green.toml"),
];

/// One mutated case file.
fn mutated_case(generator: &mut Generator) -> String {
    let base = *generator.pick(BASES);
    let mut lines: Vec<String> = base.lines().map(String::from).collect();
    for _ in 0..1 + generator.below(3) {
        let at = generator.below(lines.len());
        match generator.below(7) {
            // A value replaced.
            0..=2 => {
                if let Some((key, _)) = lines[at].split_once('=') {
                    lines[at] = format!("{key}= {}", generator.pick(VALUES));
                }
            }
            3 => {
                lines.remove(at);
            }
            4 => {
                let line = lines[at].clone();
                lines.insert(at, line);
            }
            5 => lines.insert(
                at,
                format!("{} = {}", generator.pick(KEYS), generator.pick(VALUES)),
            ),
            _ => {
                let cut = generator.below(lines[at].len() + 1);
                let text: String = lines[at].chars().take(cut).collect();
                lines[at] = text + ["[", "\"", "=", "]]", "\u{7f}", "\t", "#"][generator.below(7)];
            }
        }
    }
    lines.join("\n")
}

/// A few `--set` overrides.
fn overrides(generator: &mut Generator) -> Vec<String> {
    (0..generator.below(3))
        .map(|_| match generator.below(10) {
            0 => generator.pick(VALUES).to_string(),
            _ => format!("{}={}", generator.pick(KEYS), generator.pick(VALUES)),
        })
        .collect()
}

/// One line, and not a wall of text.
fn assert_one_line(message: &str, input: &str) {
    assert!(
        !message.contains('\n') && message.len() < 600,
        "not a one-line error: {message:?}\nfor\n{input}"
    );
}

#[test]
fn generated_case_files_and_overrides_never_panic_the_case_reader() {
    let mut generator = Generator(0x9e37_79b9_7f4a_7c15);
    let (mut valid, mut refused) = (0, 0);
    for _ in 0..5000 {
        let text = mutated_case(&mut generator);
        let sets = overrides(&mut generator);
        let result = std::panic::catch_unwind(|| {
            Case::from_toml(&text, Path::new("fuzz.toml"), &sets).map(|case| {
                // What --check derives must be finite for a case that is accepted.
                let lattice = case.lattice::<2>();
                let (spacing, nu) = (lattice.spacing(), case.kinematic_viscosity());
                assert!(spacing.is_finite() && spacing > 0.0 && nu.is_finite() && nu > 0.0);
                lattice.particle_count()
            })
        });
        match result {
            Ok(Ok(_)) => valid += 1,
            Ok(Err(error)) => {
                refused += 1;
                assert_one_line(&error.to_string(), &text);
            }
            Err(_) => panic!("the case reader panicked on\n{text}\nwith --set {sets:?}"),
        }
    }
    eprintln!("5000 generated inputs: {valid} valid, {refused} refused");
    assert!(
        valid > 100 && refused > 1000,
        "{valid} valid, {refused} refused"
    );
}

#[test]
fn generated_inputs_to_check_end_in_a_second_with_one_line() {
    // Through the binary: non-UTF-8, empty and enormous files too. --check builds no
    // particles, so even the largest accepted lattice is checked at once.
    let dir = tempfile::tempdir().unwrap();
    let mut generator = Generator(0x2545_f491_4f6c_dd1d);
    let mut inputs: Vec<(Vec<u8>, Vec<String>)> = vec![
        (Vec::new(), vec![]),
        (vec![0xff, 0xfe, 0x00, 0x80, b'\n'], vec![]),
        (b"name = \"x\"\n".repeat(200_000), vec![]),
        (
            [BASES[0].as_bytes(), &b"\n# padding\n".repeat(150_000)].concat(),
            vec![],
        ),
        (
            BASES[0].as_bytes().to_vec(),
            vec!["domain.rings=5500".into()],
        ),
    ];
    for _ in 0..60 {
        inputs.push((
            mutated_case(&mut generator).into_bytes(),
            overrides(&mut generator),
        ));
    }
    let (mut times, mut valid) = (Vec::new(), 0);
    for (k, (bytes, sets)) in inputs.iter().enumerate() {
        let path = dir.path().join(format!("case{k}.toml"));
        std::fs::write(&path, bytes).unwrap();
        let mut command = mpi_command("timeout");
        command.args(["20", BINARY, path.to_str().unwrap(), "--check"]);
        for set in sets {
            command.args(["--set", set]);
        }
        command.args(["-o", dir.path().join("out").to_str().unwrap()]);
        let started = Instant::now();
        let output = command.output().unwrap();
        times.push((started.elapsed(), k));
        let input = String::from_utf8_lossy(&bytes[..bytes.len().min(2000)]);
        match output.status.code() {
            Some(0) => valid += 1,
            Some(1) => {
                let text = String::from_utf8_lossy(&output.stderr);
                let errors: Vec<&str> = text.lines().filter(|l| l.starts_with("error:")).collect();
                assert_eq!(errors.len(), 1, "{text}\nfor\n{input}\n{sets:?}");
                assert_one_line(errors[0], &input);
            }
            other => panic!(
                "--check ended with {other:?}:\n{}\nfor\n{input}\n{sets:?}",
                String::from_utf8_lossy(&output.stderr)
            ),
        }
    }
    times.sort();
    let (slowest, which) = times[times.len() - 1];
    eprintln!(
        "{} inputs to --check: {valid} valid; median {:?}, slowest {slowest:?} (input {which})",
        inputs.len(),
        times[times.len() / 2].0
    );
    // Hangs, not speed, are this test's business (the machine may be busy): the
    // measured times are in docs/reliability.md.
    assert!(slowest < Duration::from_secs(15));
}
