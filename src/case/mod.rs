//! Case files (TOML): the schema, `--set` overrides ([`overrides`]), the keys of the
//! previous release ([`legacy`]) and the checks.
//!
//! The schema is built from the parameter types of the layers below, each of which
//! checks its own ranges and what it refuses: `[flow]` is [`Flow`], `[sph]` is [`Sph`],
//! the wall of `[domain]` a [`Wall`], `[isph]` and `[wcsph]` the schemes' own
//! [`IsphConfig`] and [`WcsphConfig`]. This module adds the run's own tables (`[time]`,
//! `[output]`, `[parallel]`) and the rules that join tables. Unknown keys and
//! out-of-range values are errors that name the key, the value and what is allowed, one
//! line each. Defaults are the paper's settings for the Lamb-Oseen dipole.
//!
//! Imports [`crate::physics`], [`crate::boundary`] and [`crate::schemes`].
pub mod domain;
pub mod legacy;
pub mod overrides;

pub use domain::{BoxDomain, Domain, Geometry};

use crate::boundary::Boundary;
use crate::physics::flows::Flow;
use crate::physics::lattice::Lattice;
use crate::physics::{within, InvalidValue, Sph};
use crate::schemes::isph::config::IsphConfig;
use crate::schemes::wcsph::config::WcsphConfig;
use crate::schemes::SchemeKind;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a case could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    #[error("cannot read case file {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("case file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    #[error("--set {text}: {reason}")]
    Override { text: String, reason: String },
}

/// `[time]`: how far the run goes and how its steps are chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Time {
    #[serde(default = "Time::default_end")]
    pub end: f64,
    /// The fraction of the stable step taken ([`crate::schemes::stability`]).
    #[serde(default = "Time::default_cfl")]
    pub cfl: f64,
    /// Fixed time step instead of the stability criteria.
    pub dt: Option<f64>,
    /// Stop after this many steps even if `end` is not reached (benchmarks).
    pub max_steps: Option<usize>,
}

impl Default for Time {
    /// The paper's: to t = 14 at CFL 1/8.
    fn default() -> Self {
        Time {
            end: Self::default_end(),
            cfl: Self::default_cfl(),
            dt: None,
            max_steps: None,
        }
    }
}

impl Time {
    fn default_end() -> f64 {
        14.0
    }
    fn default_cfl() -> f64 {
        0.125
    }

    fn check(&self) -> Result<(), InvalidValue> {
        within(
            "time.end",
            self.end,
            1e-9,
            1e9,
            "the simulated time of the run",
        )?;
        within(
            "time.cfl",
            self.cfl,
            1e-4,
            1.0,
            "the fraction of the stable step taken (the paper's 0.125)",
        )?;
        if let Some(dt) = self.dt {
            within(
                "time.dt",
                dt,
                1e-12,
                1e6,
                "a fixed step in the flow's time units",
            )?;
        }
        if self.max_steps == Some(0) {
            return Err(InvalidValue::new("time.max_steps", 0, "at least 1"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Output directory; default `out/<name>`.
    pub dir: Option<PathBuf>,
    /// Simulated time between snapshots.
    #[serde(default = "OutputConfig::default_interval")]
    pub interval: f64,
    /// Simulated time between measurements of the vorticity (x_c, y_c, circulation,
    /// enstrophy and the energy budget of `diagnostics.csv`); 0: every step. Snapshots,
    /// stops and the end always have it.
    #[serde(default)]
    pub vorticity_interval: f64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            dir: None,
            interval: Self::default_interval(),
            vorticity_interval: 0.0,
        }
    }
}

impl OutputConfig {
    fn default_interval() -> f64 {
        1.0
    }

    fn check(&self) -> Result<(), InvalidValue> {
        within(
            "output.interval",
            self.interval,
            1e-9,
            1e9,
            "the simulated time between snapshots",
        )?;
        let vorticity = self.vorticity_interval;
        if vorticity != 0.0 {
            within(
                "output.vorticity_interval",
                vorticity,
                1e-9,
                1e9,
                "the simulated time between vorticity measurements, or 0: every step",
            )?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parallel {
    /// rayon threads per rank; default: cores / ranks on the node.
    pub threads: Option<usize>,
    /// Neighbour-list builds between load re-balancing of the Hilbert-curve partition
    /// (particles change ranks only when the lists are rebuilt: every step for ISPH
    /// without preconditioner reuse, every few steps with a list skin).
    #[serde(default = "Parallel::default_rebalance_interval")]
    pub rebalance_interval: usize,
}

impl Default for Parallel {
    fn default() -> Self {
        Parallel {
            threads: None,
            rebalance_interval: Self::default_rebalance_interval(),
        }
    }
}

impl Parallel {
    fn default_rebalance_interval() -> usize {
        10
    }

    fn check(&self) -> Result<(), InvalidValue> {
        if self.threads == Some(0) {
            return Err(InvalidValue::new("parallel.threads", 0, "at least 1"));
        }
        if self.rebalance_interval == 0 {
            return Err(InvalidValue::new(
                "parallel.rebalance_interval",
                0,
                "at least 1",
            ));
        }
        Ok(())
    }
}

/// A whole case file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    pub name: String,
    pub scheme: SchemeKind,
    #[serde(default = "Case::default_dimension")]
    pub dimension: usize,
    pub flow: Flow,
    #[serde(default)]
    pub domain: Domain,
    #[serde(default)]
    pub sph: Sph,
    #[serde(default)]
    pub time: Time,
    #[serde(default)]
    pub isph: IsphConfig,
    #[serde(default)]
    pub wcsph: WcsphConfig,
    #[serde(default)]
    pub output: OutputConfig,
    #[serde(default)]
    pub parallel: Parallel,
}

/// A case as read, with the warning lines of the keys it gave under their names of the
/// previous release.
#[derive(Debug, Clone)]
pub struct Parsed {
    pub case: Case,
    pub renamed: Vec<String>,
}

/// Largest case file read: a case is a page of keys, and a larger file (a snapshot
/// passed by mistake) is refused before it is parsed.
const MAX_CASE_FILE_BYTES: u64 = 1 << 20;

/// One line from a TOML error: its message and, when known, the line number.
fn one_line_toml_error(source: &str, error: &toml::de::Error) -> String {
    let message = error.message().trim().replace('\n', " ");
    match error.span() {
        Some(span) => {
            let line = source[..span.start.min(source.len())].matches('\n').count() + 1;
            format!("{message} (line {line})")
        }
        None => message,
    }
}

impl Case {
    fn default_dimension() -> usize {
        2
    }

    /// Reads `path`, applies `overrides` ("a.b=value"), checks types and ranges.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Parsed, CaseError> {
        let read_error = |source| CaseError::Read {
            path: path.into(),
            source,
        };
        let size = std::fs::metadata(path).map_err(read_error)?.len();
        if size > MAX_CASE_FILE_BYTES {
            return Err(read_error(std::io::Error::other(format!(
                "{size} bytes, more than a case file's {MAX_CASE_FILE_BYTES}"
            ))));
        }
        let source = std::fs::read_to_string(path).map_err(read_error)?;
        Case::parse(&source, path, overrides)
    }

    /// As [`Case::load`], from TOML text (`path` only names it in errors), without the
    /// warning lines.
    pub fn from_toml(source: &str, path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
        Case::parse(source, path, overrides).map(|parsed| parsed.case)
    }

    /// As [`Case::load`], from TOML text (`path` only names it in errors).
    pub fn parse(source: &str, path: &Path, overrides: &[String]) -> Result<Parsed, CaseError> {
        let parsed = Case::read(source, path, overrides)?;
        parsed.case.check()?;
        Ok(parsed)
    }

    /// The case of a run's `case.toml`, as it was written (the keys of the previous
    /// release mapped; no range checks, which may have changed since).
    pub fn of_run(source: &str, path: &Path) -> Result<Case, CaseError> {
        Case::read(source, path, &[]).map(|parsed| parsed.case)
    }

    /// The schema of `source` with `overrides` and the keys of the previous release
    /// mapped, unchecked.
    fn read(source: &str, path: &Path, overrides: &[String]) -> Result<Parsed, CaseError> {
        let parse_error = |message: String| CaseError::Parse {
            path: path.into(),
            message,
        };
        let mut table: toml::Table =
            toml::from_str(source).map_err(|e| parse_error(one_line_toml_error(source, &e)))?;
        let overrides = overrides
            .iter()
            .map(|text| overrides::parse(text).map(|(key, value)| (text, key, value)))
            .collect::<Result<Vec<_>, _>>()?;
        let scheme = scheme_of(&table, &overrides);
        let mut renamed = legacy::upgrade(&mut table, scheme)?;
        for (text, key, value) in &overrides {
            let key = match legacy::new_key(key, scheme) {
                Some(new) => {
                    renamed.push(legacy::moved(key, &new));
                    new
                }
                None => key.clone(),
            };
            overrides::insert(&mut table, &key, value.clone()).map_err(|reason| {
                CaseError::Override {
                    text: text.to_string(),
                    reason,
                }
            })?;
        }
        // Deserialise the file itself when nothing was changed, so that error spans
        // point at its lines; otherwise the merged table (then no line is given).
        let changed = !(overrides.is_empty() && renamed.is_empty());
        let rendered;
        let text = if changed {
            rendered = toml::to_string(&table).map_err(|e| parse_error(e.to_string()))?;
            &rendered
        } else {
            source
        };
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|e| parse_error(one_line_toml_error(text, &e)))?;
        let case: Case = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let path = e.path().to_string();
            let mut message = one_line_toml_error(text, e.inner());
            if changed {
                if let Some(at) = message.rfind(" (line ") {
                    message.truncate(at);
                }
            }
            let location = if path == "." {
                String::new()
            } else {
                format!("`{path}`: ")
            };
            parse_error(format!("{location}{message}"))
        })?;
        Ok(Parsed { case, renamed })
    }

    /// The checks, table by table, then the rules that join tables: the first problem
    /// found is returned.
    pub fn check(&self) -> Result<(), InvalidValue> {
        self.check_name()?;
        self.check_dimension()?;
        self.flow.check()?;
        self.check_domain()?;
        self.sph.check()?;
        self.time.check()?;
        let support_in_h = self.sph.kernel.support_in_h();
        self.isph.check(support_in_h)?;
        self.wcsph.check(support_in_h)?;
        match self.scheme {
            SchemeKind::Isph => self.isph.check_list_skin(self.time.cfl)?,
            SchemeKind::Wcsph => WcsphConfig::refuse_isph_options(&self.isph)?,
        }
        self.output.check()?;
        self.parallel.check()?;
        // What the schemes refuse of the boundary (the dimension is 2, checked above).
        let spacing = self.lattice::<2>().spacing();
        let boundary = self.boundary::<2>(support_in_h * self.sph.h_over_dx * spacing);
        match self.scheme {
            SchemeKind::Isph => self.isph.check_boundary(boundary.as_ref()),
            SchemeKind::Wcsph => self.wcsph.check_boundary(boundary.as_ref()),
        }
    }

    fn check_name(&self) -> Result<(), InvalidValue> {
        if self.name.trim().is_empty() {
            return Err(InvalidValue::new("name", "\"\"", "must not be empty"));
        }
        if self.name.contains(['/', '\\']) || self.name == ".." || self.name == "." {
            return Err(InvalidValue::new(
                "name",
                format!("\"{}\"", self.name),
                "must be a plain name, without path separators (it names out/<name>; \
                 output.dir or -o choose another directory)",
            ));
        }
        Ok(())
    }

    fn check_dimension(&self) -> Result<(), InvalidValue> {
        match self.dimension {
            2 => Ok(()),
            3 => Err(InvalidValue::new(
                "dimension",
                3,
                "3 needs a 3D particle lattice, which does not exist yet: the ring \
                 lattice and its flows are planar (use 2)",
            )),
            other => Err(InvalidValue::new(
                "dimension",
                other,
                "2 (or, once a 3D lattice exists, 3)",
            )),
        }
    }

    /// The domain's own ranges, and that the flow fits in it.
    fn check_domain(&self) -> Result<(), InvalidValue> {
        self.domain.check(self.dimension)?;
        let reach = self.sph.kernel.support_in_h() * self.sph.h_over_dx;
        match self.geometry() {
            Geometry::Disk(lattice) => self.flow.check_in_disk(lattice.wall_radius()),
            Geometry::Box(domain) => {
                domain.check_reach(reach * domain.spacing)?;
                self.flow
                    .check_in_box(&domain.lower, &domain.upper, domain.fully_periodic())
            }
        }
    }

    /// The domain of `[domain]`.
    pub fn geometry(&self) -> Geometry {
        self.domain.geometry()
    }

    /// The lattice the particles start on.
    pub fn lattice<const D: usize>(&self) -> Box<dyn Lattice<D>> {
        self.geometry().lattice::<D>()
    }

    /// The domain's boundary, for a kernel of `support` radius.
    pub fn boundary<const D: usize>(&self, support: f64) -> Box<dyn Boundary<D>> {
        self.geometry().boundary::<D>(self.domain.wall, support)
    }

    /// Kinematic viscosity: ν = Γ/Re with Γ = 2πq for the vortices, ν = UL/Re (U = 1, L
    /// the box's length along x) for the Taylor-Green vortex.
    pub fn kinematic_viscosity(&self) -> f64 {
        match self.geometry() {
            Geometry::Box(domain)
                if self.flow.kind == crate::physics::flows::FlowKind::TaylorGreen =>
            {
                (domain.upper[0] - domain.lower[0]) / self.flow.reynolds
            }
            _ => self.flow.kinematic_viscosity(),
        }
    }

    /// Output directory (`output.dir`, default `out/<name>`).
    pub fn output_dir(&self) -> PathBuf {
        self.output
            .dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(&self.name))
    }
}

/// The scheme a case runs: the last `--set scheme=...`, else the file's (ISPH if it names
/// none, which its reading then refuses).
fn scheme_of(table: &toml::Table, overrides: &[(&String, String, toml::Value)]) -> SchemeKind {
    let named = overrides
        .iter()
        .rev()
        .find(|(_, key, _)| key == "scheme")
        .map(|(_, _, value)| value.clone())
        .or_else(|| table.get("scheme").cloned());
    match named.as_ref().and_then(toml::Value::as_str) {
        Some("wcsph") => SchemeKind::Wcsph,
        _ => SchemeKind::Isph,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::Wall;
    use crate::physics::operators::PressureGradientForm;
    use crate::physics::viscosity::ViscosityModel;
    use crate::schemes::isph::config::{Preconditioner, ViscousStep};

    const MINIMAL: &str = "name = \"t\"\nscheme = \"isph\"\n[flow]\nkind = \"lamb_oseen_dipole\"\n";

    fn load(text: &str, overrides: &[&str]) -> Result<Case, CaseError> {
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        Case::from_toml(text, Path::new("case.toml"), &overrides)
    }

    /// The one-line message of a case that must fail.
    fn error_of(text: &str, overrides: &[&str]) -> String {
        load(text, overrides).unwrap_err().to_string()
    }

    #[test]
    fn defaults_are_the_papers() {
        let case = load(MINIMAL, &[]).unwrap();
        let paper = crate::physics::lattice::RingLattice::default();
        assert_eq!(case.geometry(), Geometry::Disk(paper));
        assert_eq!(paper.rings, 126);
        assert_eq!(case.sph.h_over_dx, 1.33);
        assert_eq!(case.time.cfl, 0.125);
        assert_eq!(case.isph.pressure_solver.rtol, 1e-13);
        assert!((case.kinematic_viscosity() - std::f64::consts::PI / 100.0).abs() < 1e-15);
    }

    #[test]
    fn dimension_3_is_refused_until_a_3d_lattice_exists() {
        let three = error_of(MINIMAL, &["dimension=3"]);
        assert!(
            three.contains("`dimension`") && three.contains("3D particle lattice"),
            "{three}"
        );
        let four = error_of(MINIMAL, &["dimension=4"]);
        assert!(four.contains("`dimension`"), "{four}");
        assert_eq!(load(MINIMAL, &["dimension=2"]).unwrap().dimension, 2);
    }

    #[test]
    fn overrides_are_type_checked() {
        let case = load(
            MINIMAL,
            &["domain.rings=60", "time.end=2", "sph.viscosity=takeda"],
        )
        .unwrap();
        assert_eq!((case.domain.rings, case.time.end), (Some(60), 2.0));
        assert_eq!(case.sph.viscosity, ViscosityModel::Takeda);
        let error = error_of(MINIMAL, &["domain.rings=many"]);
        assert!(
            error.contains("`domain.rings`") && error.contains("many"),
            "{error}"
        );
    }

    #[test]
    fn the_keys_of_the_previous_release_reach_their_new_place_with_one_line_each() {
        let old =
            format!("{MINIMAL}[time]\nviscosity = \"crank_nicolson\"\n[solver]\npc = \"hypre\"\n");
        let parsed = Case::parse(
            &old,
            Path::new("case.toml"),
            &[
                "solver.rtol=1e-8".into(),
                "time.projection=incremental".into(),
            ],
        )
        .unwrap();
        let case = &parsed.case;
        assert_eq!(case.isph.viscous_step, ViscousStep::CrankNicolson);
        assert_eq!(case.isph.pressure_solver.pc, Preconditioner::Hypre);
        assert_eq!(case.isph.pressure_solver.rtol, 1e-8);
        assert!(case.isph.projection.is_incremental());
        assert_eq!(
            parsed.renamed,
            [
                "time.viscosity is now isph.viscous_step",
                "solver.pc is now isph.pressure_solver.pc",
                "solver.rtol is now isph.pressure_solver.rtol",
                "time.projection is now isph.projection",
            ]
        );
        // A WCSPH case's [solver] was its balanced start's.
        let wcsph = load(MINIMAL, &["scheme=wcsph", "solver.pc=jacobi"]).unwrap();
        assert_eq!(wcsph.wcsph.balanced_start_solver.pc, Preconditioner::Jacobi);
        // The new form is what the case writes back.
        let written = toml::to_string(case).unwrap();
        assert!(written.contains("[isph.pressure_solver]") && !written.contains("[solver]"));
        assert_eq!(
            &Case::of_run(&written, Path::new("case.toml")).unwrap(),
            case
        );
    }

    #[test]
    fn errors_name_the_key() {
        let unknown = error_of(&format!("{MINIMAL}[domain]\nrimgs = 3\n"), &[]);
        assert!(
            unknown.contains("rimgs") && !unknown.contains('\n'),
            "{unknown}"
        );
        let negative = error_of(MINIMAL, &["flow.reynolds=-5"]);
        assert!(
            negative.contains("flow.reynolds") && negative.contains("-5"),
            "{negative}"
        );
        let small_h = error_of(MINIMAL, &["sph.h_over_dx=0.9"]);
        assert!(small_h.contains("sph.h_over_dx"), "{small_h}");
        let malformed = error_of("name = \n", &[]);
        assert!(
            malformed.contains("line 1") && !malformed.contains('\n'),
            "{malformed}"
        );
        let kind = error_of(MINIMAL, &["flow.kind=vortex"]);
        assert!(kind.contains("flow.kind"), "{kind}");
        let form = error_of(MINIMAL, &["wcsph.pressure_gradient=tensile"]);
        assert!(
            form.contains("wcsph.pressure_gradient") && form.contains("tensile_control"),
            "{form}"
        );
        let start = error_of(MINIMAL, &["wcsph.start=projected"]);
        assert!(
            start.contains("wcsph.start") && start.contains("balanced"),
            "{start}"
        );
        let tic = load(MINIMAL, &["wcsph.pressure_gradient=tensile_control"]).unwrap();
        assert_eq!(
            tic.wcsph.pressure_gradient,
            PressureGradientForm::TensileControl
        );
        for support in ["0.5", "3.5"] {
            let set = format!("isph.pressure_solver.preconditioner_support={support}");
            let error = error_of(MINIMAL, &[&set]);
            assert!(
                error.contains("`isph.pressure_solver.preconditioner_support`")
                    && error.contains(support),
                "{error}"
            );
        }
        assert!(load(MINIMAL, &["isph.pressure_solver.preconditioner_support=2"]).is_ok());
    }

    #[test]
    fn values_without_a_meaning_are_refused_by_key() {
        for (set, key) in [
            ("flow.swirl=0", "flow.swirl"),
            ("domain.boundary_rows=0", "domain.boundary_rows"),
            ("flow.half_separation=25", "flow.half_separation"),
            // The fixed rings start at 19.68, so a core of radius 1 at 19 reaches them.
            ("flow.half_separation=19", "flow.half_separation"),
            ("domain.rings=7000", "domain.rings"),
            (
                "isph.pressure_solver.reuse_preconditioner_steps=17",
                "isph.pressure_solver.reuse_preconditioner_steps",
            ),
            (
                "isph.pressure_solver.max_iterations=0",
                "isph.pressure_solver.max_iterations",
            ),
            (
                "isph.pressure_solver.max_iterations=3000000000",
                "isph.pressure_solver.max_iterations",
            ),
            ("name=\"../elsewhere\"", "name"),
            ("wcsph.density_diffusion=-0.1", "wcsph.density_diffusion"),
            ("wcsph.artificial_stress=2", "wcsph.artificial_stress"),
            ("isph.density_relaxation=1.5", "isph.density_relaxation"),
            ("isph.density_relaxation=-0.1", "isph.density_relaxation"),
            (
                "output.vorticity_interval=-0.01",
                "output.vorticity_interval",
            ),
        ] {
            let error = error_of(MINIMAL, &[set]);
            assert!(error.contains(&format!("`{key}`")), "{set}: {error}");
        }
        for fine in [
            "flow.swirl=-0.5",
            "isph.pressure_solver.reuse_preconditioner_steps=16",
            "flow.half_separation=18.5",
            "output.vorticity_interval=0.01",
        ] {
            assert!(load(MINIMAL, &[fine]).is_ok(), "{fine}");
        }
        // One vortex at the origin has no use for half_separation.
        assert!(load(MINIMAL, &["flow.kind=lamb_oseen", "domain.radius=1.5"]).is_ok());
    }

    /// Positive quantities as small as the smallest f64 pass a check for > 0 and end in
    /// a NaN at the first step: each has a range of what is physical.
    #[test]
    fn every_positive_quantity_has_a_physical_range() {
        for key in [
            "time.cfl",
            "time.end",
            "time.dt",
            "flow.density",
            "flow.swirl",
            "flow.reynolds",
            "flow.half_separation",
            "domain.radius",
            "output.interval",
            "output.vorticity_interval",
            "wcsph.sound_speed",
            "isph.pressure_solver.rtol",
            "isph.viscous_solver.rtol",
        ] {
            for value in ["1e-320", "1e300"] {
                let set = format!("{key}={value}");
                let error = error_of(MINIMAL, &[&set]);
                assert!(
                    error.contains(&format!("`{key}`")) && error.contains("allowed"),
                    "{set}: {error}"
                );
            }
        }
    }

    #[test]
    fn the_far_field_wall_refuses_the_steps_that_take_the_wall_at_rest() {
        let far = "domain.wall=far_field";
        assert_eq!(load(MINIMAL, &[far]).unwrap().domain.wall, Wall::FarField);
        assert_eq!(load(MINIMAL, &[]).unwrap().domain.wall, Wall::Resting);
        let implicit = error_of(MINIMAL, &[far, "isph.viscous_step=implicit"]);
        assert!(
            implicit.contains("`isph.viscous_step`") && implicit.contains("far_field"),
            "{implicit}"
        );
        let leapfrog = error_of(MINIMAL, &[far, "isph.time_integration=leapfrog"]);
        assert!(
            leapfrog.contains("`isph.time_integration`") && leapfrog.contains("far_field"),
            "{leapfrog}"
        );
        let balanced = error_of(MINIMAL, &[far, "scheme=wcsph", "wcsph.start=balanced"]);
        assert!(
            balanced.contains("`wcsph.start`") && balanced.contains("far_field"),
            "{balanced}"
        );
        assert!(load(MINIMAL, &[far, "scheme=wcsph"]).is_ok());
        assert!(error_of(MINIMAL, &["domain.wall=open"]).contains("domain.wall"));
    }

    #[test]
    fn a_missing_file_says_its_cause_once() {
        let error = Case::load(Path::new("no/such/case.toml"), &[]).unwrap_err();
        let message = format!("{:#}", anyhow::Error::new(error));
        assert_eq!(
            message.matches("No such file or directory").count(),
            1,
            "{message}"
        );
    }
}
