//! `[domain]`: where the particles are. Either the paper's disc, a ring lattice of
//! `radius` and `rings` inside `boundary_rows` rings of dummy particles whose `wall` says
//! what they do, or a box from `lower` to `upper` filled at `spacing` (square or
//! hexagonal, `lattice`), each axis `periodic` or bounded by `boundary_rows` layers of
//! dummy particles at rest. Which one a case is follows from the keys it gives; giving
//! keys of both is an error.
use crate::boundary::{periodic::PeriodicBoundary, Boundary, Wall};
use crate::physics::lattice::cartesian::whole_steps;
use crate::physics::lattice::{BoxLattice, BoxPacking, Lattice, RingLattice};
use crate::physics::periodic::PeriodicBox;
use crate::physics::{within, InvalidValue};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// `[domain]` as the case file gives it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// R, radius of the disc (default 20).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// nr, number of rings (Δp = R/nr; default 126).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rings: Option<usize>,
    /// Rows of dummy particles: the disc's outermost rings, or the layers beyond each
    /// bounded face of a box (default 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boundary_rows: Option<usize>,
    /// What the disc's dummy particles do.
    #[serde(default)]
    pub wall: Wall,
    /// The box's lower corner, one coordinate per axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower: Option<Vec<f64>>,
    /// The box's upper corner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<Vec<f64>>,
    /// Δp of the box's lattice: each length must be a whole number of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spacing: Option<f64>,
    /// Per axis, whether the box is periodic along it (default: every axis).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub periodic: Option<Vec<bool>>,
    /// How the box's sites are packed (default square).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice: Option<BoxPacking>,
}

/// A box domain, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxDomain {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub spacing: f64,
    pub periodic: Vec<bool>,
    pub packing: BoxPacking,
    pub boundary_rows: usize,
}

/// The two kinds of domain.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    Disk(RingLattice),
    Box(BoxDomain),
}

/// The most sites a box may hold: as many as a snapshot can gather.
const MAX_BOX_PARTICLES: f64 = crate::physics::particles::MAX_SNAPSHOT_PARTICLES as f64;

impl Domain {
    fn is_box(&self) -> bool {
        self.lower.is_some()
            || self.upper.is_some()
            || self.spacing.is_some()
            || self.periodic.is_some()
            || self.lattice.is_some()
    }

    fn boundary_rows(&self) -> usize {
        self.boundary_rows.unwrap_or(3)
    }

    /// The domain these keys describe (not yet checked: see [`Domain::check`]).
    pub fn geometry(&self) -> Geometry {
        if self.is_box() {
            let lower = self.lower.clone().unwrap_or_default();
            let periodic = self
                .periodic
                .clone()
                .unwrap_or_else(|| vec![true; lower.len()]);
            Geometry::Box(BoxDomain {
                upper: self.upper.clone().unwrap_or_default(),
                lower,
                spacing: self.spacing.unwrap_or(f64::NAN),
                periodic,
                packing: self.lattice.unwrap_or_default(),
                boundary_rows: self.boundary_rows(),
            })
        } else {
            let default = RingLattice::default();
            Geometry::Disk(RingLattice {
                radius: self.radius.unwrap_or(default.radius),
                rings: self.rings.unwrap_or(default.rings),
                boundary_rows: self.boundary_rows(),
            })
        }
    }

    /// The keys' own ranges in `dimension` dimensions, one line per problem.
    pub fn check(&self, dimension: usize) -> Result<(), InvalidValue> {
        match self.geometry() {
            Geometry::Disk(lattice) => check_disk(&lattice),
            Geometry::Box(domain) => {
                for (key, given) in [
                    ("radius", self.radius.is_some()),
                    ("rings", self.rings.is_some()),
                ] {
                    if given {
                        return Err(InvalidValue::new(
                            &format!("domain.{key}"),
                            "given",
                            "a key of the disc, and this domain is a box (it gives lower, \
                             upper, spacing, periodic or lattice): give one kind of domain",
                        ));
                    }
                }
                if self.wall != Wall::Resting {
                    return Err(InvalidValue::new(
                        "domain.wall",
                        format!("\"{}\"", self.wall.name()),
                        "a box's bounded faces are dummy particles at rest and its periodic \
                         ones have no wall: the far-field wall belongs to the disc",
                    ));
                }
                domain.check(dimension)
            }
        }
    }
}

fn check_disk(lattice: &RingLattice) -> Result<(), InvalidValue> {
    within("domain.radius", lattice.radius, 1e-3, 1e6, "R of the disc")?;
    if lattice.rings < 4 {
        return Err(InvalidValue::new(
            "domain.rings",
            lattice.rings,
            "at least 4",
        ));
    }
    let particles = if lattice.rings <= MAX_COUNTED_RINGS {
        lattice.particle_count()
    } else {
        usize::MAX
    };
    let limit = crate::physics::particles::MAX_SNAPSHOT_PARTICLES;
    if particles > limit {
        return Err(InvalidValue::new(
            "domain.rings",
            lattice.rings,
            format!(
                "at most {limit} particles (about π rings²): a snapshot is gathered with \
                 MPI's 32-bit counts"
            ),
        ));
    }
    if lattice.boundary_rows == 0 {
        return Err(InvalidValue::new(
            "domain.boundary_rows",
            0,
            "at least 1 (the rows of fixed particles are the wall)",
        ));
    }
    if lattice.boundary_rows >= lattice.rings {
        return Err(InvalidValue::new(
            "domain.boundary_rows",
            lattice.boundary_rows,
            format!("fewer than domain.rings = {}", lattice.rings),
        ));
    }
    Ok(())
}

/// The most rings counted site by site (about π 10¹⁰ sites): a larger lattice is refused
/// without counting it.
const MAX_COUNTED_RINGS: usize = 100_000;

/// A list of numbers as the case file writes it.
fn listed<T: std::fmt::Display>(values: &[T]) -> String {
    let items: Vec<String> = values.iter().map(|v| v.to_string()).collect();
    format!("[{}]", items.join(", "))
}

impl BoxDomain {
    fn check(&self, dimension: usize) -> Result<(), InvalidValue> {
        for (key, length) in [
            ("lower", self.lower.len()),
            ("upper", self.upper.len()),
            ("periodic", self.periodic.len()),
        ] {
            if length != dimension {
                return Err(InvalidValue::new(
                    &format!("domain.{key}"),
                    format!("{length} entries"),
                    format!("one per axis: {dimension} for dimension = {dimension}"),
                ));
            }
        }
        if !(self.spacing > 0.0 && self.spacing.is_finite()) {
            return Err(InvalidValue::new(
                "domain.spacing",
                self.spacing,
                "Δp > 0 of the box's lattice",
            ));
        }
        if self.packing == BoxPacking::Hexagonal && dimension != 2 {
            return Err(InvalidValue::new(
                "domain.lattice",
                "\"hexagonal\"",
                "two-dimensional only (use \"square\")",
            ));
        }
        let mut sites = 1.0;
        for axis in 0..dimension {
            let (low, high) = (self.lower[axis], self.upper[axis]);
            if !(low.is_finite() && high.is_finite() && high > low) {
                return Err(InvalidValue::new(
                    "domain.upper",
                    listed(&self.upper),
                    format!(
                        "above domain.lower = {} along every axis",
                        listed(&self.lower)
                    ),
                ));
            }
            let length = high - low;
            let steps = length / self.spacing;
            // The hexagonal rows along y stretch to fit; every other length is whole.
            let hexagonal_rows = self.packing == BoxPacking::Hexagonal && axis == 1;
            if !hexagonal_rows && whole_steps(length, self.spacing).is_none() {
                let (below, above) = (steps.floor().max(1.0), steps.floor().max(1.0) + 1.0);
                return Err(InvalidValue::new(
                    "domain.spacing",
                    self.spacing,
                    format!(
                        "the box's length {length} along axis {axis} is {steps:.6} spacings, \
                         not a whole number: the nearest lengths that fit are {} and {} \
                         (or a spacing of {} or {})",
                        below * self.spacing,
                        above * self.spacing,
                        length / above,
                        length / below,
                    ),
                ));
            }
            sites *= steps + 2.0 * self.boundary_rows as f64;
        }
        if sites > MAX_BOX_PARTICLES {
            return Err(InvalidValue::new(
                "domain.spacing",
                self.spacing,
                format!(
                    "at most {MAX_BOX_PARTICLES} particles (this box would hold {sites:.3e}): \
                     a snapshot is gathered with MPI's 32-bit counts"
                ),
            ));
        }
        if self.boundary_rows == 0 && self.periodic.iter().any(|p| !p) {
            return Err(InvalidValue::new(
                "domain.boundary_rows",
                0,
                "at least 1 along a bounded axis (its layers of dummy particles are the wall)",
            ));
        }
        Ok(())
    }

    /// The box's periodic axes; `reach` is what the kernel sees beyond a face, and every
    /// periodic length must hold more than two of it (no particle may see two copies of
    /// another).
    pub fn check_reach(&self, reach: f64) -> Result<(), InvalidValue> {
        for axis in 0..self.lower.len() {
            let length = self.upper[axis] - self.lower[axis];
            if self.periodic[axis] && length <= 2.0 * reach {
                return Err(InvalidValue::new(
                    "domain.upper",
                    listed(&self.upper),
                    format!(
                        "the periodic length {length} along axis {axis} must exceed twice the \
                         kernel's support with the lists' skin, {:.4} (a particle would see \
                         two copies of another)",
                        2.0 * reach
                    ),
                ));
            }
        }
        Ok(())
    }

    fn corners<const D: usize>(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        (
            SVector::<f64, D>::from_fn(|axis, _| self.lower[axis]),
            SVector::<f64, D>::from_fn(|axis, _| self.upper[axis]),
        )
    }

    /// The box and its periodic axes.
    pub fn periodic_box<const D: usize>(&self) -> PeriodicBox<D> {
        let (lower, upper) = self.corners::<D>();
        PeriodicBox {
            lower,
            upper,
            periodic: std::array::from_fn(|axis| self.periodic[axis]),
        }
    }

    /// The box's lattice.
    pub fn lattice<const D: usize>(&self) -> BoxLattice<D> {
        let walls = std::array::from_fn(|axis| {
            if self.periodic[axis] {
                0
            } else {
                self.boundary_rows
            }
        });
        BoxLattice::new(self.corners::<D>(), self.spacing, self.packing, walls)
    }

    /// Every axis periodic.
    pub fn fully_periodic(&self) -> bool {
        self.periodic.iter().all(|&p| p)
    }
}

impl Geometry {
    /// The lattice the particles start on.
    pub fn lattice<const D: usize>(&self) -> Box<dyn Lattice<D>> {
        match self {
            Geometry::Disk(lattice) => Box::new(*lattice),
            Geometry::Box(domain) => Box::new(domain.lattice::<D>()),
        }
    }

    /// The boundary of the domain: the disc's `wall` around its ring lattice, or the
    /// box's periodic faces (for a kernel of `support` radius).
    pub fn boundary<const D: usize>(&self, wall: Wall, support: f64) -> Box<dyn Boundary<D>> {
        match self {
            Geometry::Disk(lattice) => wall.boundary::<D>(lattice, support),
            Geometry::Box(domain) => Box::new(PeriodicBoundary::new(domain.periodic_box::<D>())),
        }
    }

    /// What `--check` says of the domain: the disc's wall and rings, or the box.
    pub fn describe(&self, wall: Wall) -> String {
        match self {
            Geometry::Disk(lattice) => format!("wall {}), rings = {}", wall.name(), lattice.rings),
            Geometry::Box(domain) => format!(
                "periodic {}), box = {} to {}, lattice {}",
                listed(&domain.periodic),
                listed(&domain.lower),
                listed(&domain.upper),
                domain.packing.name()
            ),
        }
    }

    /// The region over which the vorticity's circulation and centroid are measured: the
    /// inner disc r < R/2 of the ring lattice, the whole box.
    pub fn vorticity_region(&self) -> f64 {
        match self {
            Geometry::Disk(lattice) => 0.5 * lattice.radius,
            Geometry::Box(_) => f64::INFINITY,
        }
    }
}
