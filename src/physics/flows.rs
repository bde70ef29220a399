//! The initial flows of section IV (`[flow]`), their exact solutions where one is
//! known, and the initial particles: a flow set on a lattice's sites
//! ([`crate::physics::lattice`]).
use super::lattice::Lattice;
use super::particles::{Particle, Particles};
use super::InvalidValue;
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// The initial flow (`flow.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowKind {
    /// Counter-rotating Lamb-Oseen dipole, eqs. (14)-(15).
    LambOseenDipole,
    /// The same dipole with the axial flow of eq. (18), W (e^{-r₋²} + e^{-r₊²})
    /// (section VII).
    BatchelorDipole,
    /// One Batchelor vortex at the origin: Lamb-Oseen swirl and the axial flow W e^{-r²}
    /// (exact viscous decay known).
    Batchelor,
    /// One Lamb-Oseen vortex at the origin (exact viscous decay known).
    LambOseen,
    /// The Taylor-Green vortex of a periodic square box of side L from its lower corner,
    /// U = 1 ([`taylor_green_velocity`]; exact at every Reynolds number).
    TaylorGreen,
    /// Fluid at rest.
    Still,
}

impl FlowKind {
    /// The pair of vortices at (±x₀, 0), with or without axial flow.
    pub fn is_dipole(self) -> bool {
        matches!(self, FlowKind::LambOseenDipole | FlowKind::BatchelorDipole)
    }

    /// A flow with axial velocity (`flow.axial_velocity` applies).
    pub fn has_axial_flow(self) -> bool {
        matches!(self, FlowKind::BatchelorDipole | FlowKind::Batchelor)
    }

    pub fn name(self) -> &'static str {
        match self {
            FlowKind::LambOseenDipole => "lamb_oseen_dipole",
            FlowKind::BatchelorDipole => "batchelor_dipole",
            FlowKind::Batchelor => "batchelor",
            FlowKind::LambOseen => "lamb_oseen",
            FlowKind::TaylorGreen => "taylor_green",
            FlowKind::Still => "still",
        }
    }
}

/// The initial flow and the fluid (`[flow]`). Its vortices have core radius 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flow {
    pub kind: FlowKind,
    /// Swirl parameter q; each vortex has circulation Γ = 2πq.
    #[serde(default = "Flow::default_swirl")]
    pub swirl: f64,
    /// x₀: the vortices of a dipole sit at (±x₀, 0).
    #[serde(default = "Flow::default_half_separation")]
    pub half_separation: f64,
    /// Re = Γ/ν.
    #[serde(default = "Flow::default_reynolds")]
    pub reynolds: f64,
    /// ρ₀.
    #[serde(default = "Flow::default_density")]
    pub density: f64,
    /// W, the peak axial velocity of each Batchelor vortex (eq. (18)); the swirl ratio is
    /// q/W (the paper's 0.5 with the defaults q = 0.5, W = 1). Only for the Batchelor flows.
    #[serde(default = "Flow::default_axial_velocity")]
    pub axial_velocity: f64,
}

impl Flow {
    fn default_swirl() -> f64 {
        0.5
    }
    fn default_half_separation() -> f64 {
        2.0
    }
    fn default_reynolds() -> f64 {
        100.0
    }
    fn default_density() -> f64 {
        1.0
    }
    fn default_axial_velocity() -> f64 {
        1.0
    }

    /// The paper's Lamb-Oseen dipole (section IV): q = 0.5, x₀ = 2, Re = 100, ρ₀ = 1.
    pub fn lamb_oseen_dipole() -> Self {
        Flow {
            kind: FlowKind::LambOseenDipole,
            swirl: Self::default_swirl(),
            half_separation: Self::default_half_separation(),
            reynolds: Self::default_reynolds(),
            density: Self::default_density(),
            axial_velocity: Self::default_axial_velocity(),
        }
    }

    /// Kinematic viscosity ν = Γ/Re with Γ = 2π|q|.
    pub fn kinematic_viscosity(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.swirl.abs() / self.reynolds
    }

    /// What is physical for each value, checked before anything else reads them. The
    /// flows are set in units of the core radius 1 and a speed of order q: the ranges
    /// keep every velocity, energy and ν a normal floating-point number.
    pub fn check(&self) -> Result<(), InvalidValue> {
        if !(self.swirl.is_finite() && (1e-6..=1e6).contains(&self.swirl.abs())) {
            return Err(InvalidValue::new(
                "flow.swirl",
                self.swirl,
                "allowed 1e-6 <= |swirl| <= 1e6: it sets the speeds and, with Re, the \
                 viscosity ν = 2π|swirl|/Re",
            ));
        }
        super::within(
            "flow.half_separation",
            self.half_separation,
            1e-3,
            1e6,
            "the \
             distance of each vortex from the axis, in core radii",
        )?;
        super::within(
            "flow.reynolds",
            self.reynolds,
            1e-3,
            1e9,
            "Re = 2π|swirl|/ν",
        )?;
        super::within("flow.density", self.density, 1e-6, 1e6, "ρ₀")?;
        if !(self.axial_velocity.is_finite() && self.axial_velocity.abs() <= 1e6) {
            return Err(InvalidValue::new(
                "flow.axial_velocity",
                self.axial_velocity,
                "allowed |axial_velocity| <= 1e6 (W of eq. (18))",
            ));
        }
        Ok(())
    }

    /// A flow of a box in a disc is refused; a dipole's vortices (core radius 1, at ±x₀)
    /// must lie in the fluid, inside the `wall_radius` where the dummy particles start.
    pub fn check_in_disk(&self, wall_radius: f64) -> Result<(), InvalidValue> {
        if self.kind == FlowKind::TaylorGreen {
            return Err(InvalidValue::new(
                "flow.kind",
                "\"taylor_green\"",
                "a flow of a periodic box, and this domain is a disc: give domain.lower, \
                 domain.upper and domain.spacing",
            ));
        }
        if self.kind.is_dipole() && self.half_separation + 1.0 >= wall_radius {
            return Err(InvalidValue::new(
                "flow.half_separation",
                self.half_separation,
                format!(
                    "must be less than {:.4}: the fixed rings start at r = {wall_radius:.4}, \
                     and each vortex's core (radius 1) must lie in the fluid",
                    wall_radius - 1.0
                ),
            ));
        }
        Ok(())
    }
}

impl Flow {
    /// A flow of the disc in a box is refused; the Taylor-Green vortex needs a square box
    /// periodic along both axes (in the plane).
    pub fn check_in_box(
        &self,
        lower: &[f64],
        upper: &[f64],
        fully_periodic: bool,
    ) -> Result<(), InvalidValue> {
        match self.kind {
            FlowKind::Still => Ok(()),
            FlowKind::TaylorGreen => {
                let (width, height) = (upper[0] - lower[0], upper[1] - lower[1]);
                if !fully_periodic || (width - height).abs() > 1e-12 * width || lower.len() != 2 {
                    return Err(InvalidValue::new(
                        "flow.kind",
                        "\"taylor_green\"",
                        format!(
                            "needs a square box periodic along every axis in 2D (this one is \
                             {width} x {height}, periodic: {fully_periodic})"
                        ),
                    ));
                }
                Ok(())
            }
            other => Err(InvalidValue::new(
                "flow.kind",
                format!("\"{}\"", other.name()),
                "a flow of the disc (its vortices sit at the origin), and this domain is a \
                 box: give domain.radius and domain.rings, or flow.kind = \"taylor_green\"",
            )),
        }
    }
}

/// The Taylor-Green vortex of a periodic square of side L from `lower`, U = 1, at
/// kinematic viscosity ν and time t: with k = 2π/L and x measured from `lower`,
/// u = -cos(kx) sin(ky) F, v = sin(kx) cos(ky) F, F = exp(-2νk²t) (PySPH's
/// `taylor_green` example: exp(-8π²t/Re) for L = 1).
pub fn taylor_green_velocity(
    lower: SVector<f64, 2>,
    side: f64,
    nu: f64,
    t: f64,
    x: SVector<f64, 2>,
) -> SVector<f64, 2> {
    let k = 2.0 * std::f64::consts::PI / side;
    let decay = (-2.0 * nu * k * k * t).exp();
    let (kx, ky) = (k * (x[0] - lower[0]), k * (x[1] - lower[1]));
    SVector::<f64, 2>::new(-kx.cos() * ky.sin() * decay, kx.sin() * ky.cos() * decay)
}

/// A flow whose exact velocity is known at every time, in the plane of the first two
/// axes: what the run's error columns compare the particles with.
pub trait ExactFlow: Sync {
    /// The exact velocity at `x` and time `t`.
    fn velocity(&self, x: SVector<f64, 2>, t: f64) -> SVector<f64, 2>;
    /// The exact kinetic energy ½ρ∫|v|² of the whole domain at time `t`.
    fn kinetic_energy(&self, t: f64) -> f64;
}

/// The Taylor-Green vortex of a periodic square ([`taylor_green_velocity`]).
#[derive(Debug, Clone, Copy)]
pub struct TaylorGreen {
    pub lower: SVector<f64, 2>,
    pub side: f64,
    pub nu: f64,
    pub density: f64,
}

impl ExactFlow for TaylorGreen {
    fn velocity(&self, x: SVector<f64, 2>, t: f64) -> SVector<f64, 2> {
        taylor_green_velocity(self.lower, self.side, self.nu, t, x)
    }

    /// ½ρ∫|v|² = ρL²F²/4 (each of cos² sin² averages ¼ over the square).
    fn kinetic_energy(&self, t: f64) -> f64 {
        let k = 2.0 * std::f64::consts::PI / self.side;
        0.25 * self.density * self.side * self.side * (-4.0 * self.nu * k * k * t).exp()
    }
}

impl Flow {
    /// The exact solution of this flow on a box from `lower` of side `side` at kinematic
    /// viscosity `nu`, where the run measures its errors against one (the Taylor-Green
    /// vortex).
    pub fn exact(&self, lower: SVector<f64, 2>, side: f64, nu: f64) -> Option<TaylorGreen> {
        (self.kind == FlowKind::TaylorGreen).then_some(TaylorGreen {
            lower,
            side,
            nu,
            density: self.density,
        })
    }
}

/// Its pressure, p = -ρ (cos(2kx) + cos(2ky)) F²/4, to an additive constant.
pub fn taylor_green_pressure(
    lower: SVector<f64, 2>,
    side: f64,
    nu: f64,
    t: f64,
    density: f64,
    x: SVector<f64, 2>,
) -> f64 {
    let k = 2.0 * std::f64::consts::PI / side;
    let decay = (-2.0 * nu * k * k * t).exp();
    let (kx, ky) = (k * (x[0] - lower[0]), k * (x[1] - lower[1]));
    -0.25 * density * ((2.0 * kx).cos() + (2.0 * ky).cos()) * decay * decay
}

/// (1 - e^{-r²})/r², the Lamb-Oseen profile divided by r (its limit 1 at r = 0).
fn lamb_oseen_profile(r2: f64) -> f64 {
    if r2 < 1e-12 {
        1.0 - 0.5 * r2
    } else {
        -(-r2).exp_m1() / r2
    }
}

/// Velocity of a Lamb-Oseen vortex of core radius 1 at the origin with swirl q
/// (circulation Γ = 2πq, counter-clockwise for q > 0): v = q (1 - e^{-r²})/r² (-y, x).
pub fn lamb_oseen_velocity(q: f64, x: SVector<f64, 2>) -> SVector<f64, 2> {
    let f = lamb_oseen_profile(x.norm_squared());
    SVector::<f64, 2>::new(-q * x[1] * f, q * x[0] * f)
}

/// The counter-rotating dipole of eqs. (14)-(15), with the sign lost in print restored:
/// a vortex of circulation +Γ at (+x₀, 0) and one of -Γ at (-x₀, 0). With f(r) as in
/// [`lamb_oseen_velocity`] and r₊, r₋ the distances to (+x₀,0), (-x₀,0):
/// vx = q y (f(r₋) - f(r₊)), vy = q ((x - x₀) f(r₊) - (x + x₀) f(r₋)).
/// The pair self-propels towards -y.
pub fn lamb_oseen_dipole_velocity(q: f64, x0: f64, x: SVector<f64, 2>) -> SVector<f64, 2> {
    let shift = SVector::<f64, 2>::new(x0, 0.0);
    lamb_oseen_velocity(q, x - shift) + lamb_oseen_velocity(-q, x + shift)
}

/// Axial velocity of the Batchelor dipole, eq. (18): vz = W (e^{-r₋²} + e^{-r₊²}).
pub fn batchelor_axial_velocity(w: f64, x0: f64, x: SVector<f64, 2>) -> f64 {
    let (plus, minus) = (
        (x[0] - x0).powi(2) + x[1] * x[1],
        (x[0] + x0).powi(2) + x[1] * x[1],
    );
    w * ((-minus).exp() + (-plus).exp())
}

/// Axial velocity of one Batchelor vortex at the origin, core radius 1: vz = W e^{-r²}.
pub fn batchelor_vortex_axial_velocity(w: f64, x: SVector<f64, 2>) -> f64 {
    w * (-x.norm_squared()).exp()
}

/// The exact axial velocity of a decaying Batchelor vortex (z-independent, so vz obeys
/// the heat equation with diffusivity ν): vz(r, t) = W e^{-r²/(1+4νt)}/(1 + 4νt).
pub fn batchelor_exact_axial_velocity(w: f64, nu: f64, r: f64, t: f64) -> f64 {
    let spread = 1.0 + 4.0 * nu * t;
    w * (-r * r / spread).exp() / spread
}

/// Exact maximum speed of a decaying Lamb-Oseen vortex: v_θ = Γ/(2πr)(1 - e^{-r²/(1+4νt)})
/// peaks at r = 1.12091 √(1+4νt) with value 0.638 q/√(1+4νt).
pub fn lamb_oseen_exact_vmax(q: f64, nu: f64, t: f64) -> f64 {
    let spread = (1.0 + 4.0 * nu * t).sqrt();
    // max over s of (1 - e^{-s²})/s, by golden-section search on [0.5, 2].
    let profile = |s: f64| -(-s * s).exp_m1() / s;
    let (mut lo, mut hi) = (0.5f64, 2.0f64);
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..100 {
        let m1 = hi - ratio * (hi - lo);
        let m2 = lo + ratio * (hi - lo);
        if profile(m1) < profile(m2) {
            lo = m1;
        } else {
            hi = m2;
        }
    }
    q * profile(0.5 * (lo + hi)) / spread
}

/// This rank's initial particles, before decomposition: rank r takes the lattice sites
/// with id ≡ r (mod ranks); the first migration sorts them out. The flows are planar:
/// their velocity lies in the plane of the first two axes, and the axial velocity of a
/// Batchelor flow is the scalar `axial_velocity` in 2D.
pub fn initial_particles<const D: usize>(
    flow: &Flow,
    lattice: &dyn Lattice<D>,
    rank: usize,
    ranks: usize,
) -> Particles<D> {
    let rho0 = flow.density;
    let mass = rho0 * lattice.particle_volume();
    // The Taylor-Green vortex fills a fully periodic box, which is its lattice's bounds.
    let (lower, upper) = lattice.bounds();
    let corner = SVector::<f64, 2>::from_fn(|axis, _| lower.get(axis).copied().unwrap_or(0.0));
    let side = upper[0] - lower[0];
    let (q, x0, w) = (flow.swirl, flow.half_separation, flow.axial_velocity);
    let embed = |v: SVector<f64, 2>| {
        SVector::<f64, D>::from_fn(|axis, _| v.get(axis).copied().unwrap_or(0.0))
    };
    Particles::from_particles(
        lattice
            // The sites crate::parallel::decomposition::initial_rank gives this rank.
            .sites_of(rank, ranks)
            .map(|site| {
                let x = SVector::<f64, 2>::from_fn(|axis, _| site.position[axis]);
                let (velocity, axial) = match flow.kind {
                    _ if site.boundary => (SVector::<f64, 2>::zeros(), 0.0),
                    FlowKind::LambOseenDipole => (lamb_oseen_dipole_velocity(q, x0, x), 0.0),
                    FlowKind::BatchelorDipole => (
                        lamb_oseen_dipole_velocity(q, x0, x),
                        batchelor_axial_velocity(w, x0, x),
                    ),
                    FlowKind::LambOseen => (lamb_oseen_velocity(q, x), 0.0),
                    FlowKind::Batchelor => (
                        lamb_oseen_velocity(q, x),
                        batchelor_vortex_axial_velocity(w, x),
                    ),
                    FlowKind::TaylorGreen => {
                        (taylor_green_velocity(corner, side, 0.0, 0.0, x), 0.0)
                    }
                    FlowKind::Still => (SVector::<f64, 2>::zeros(), 0.0),
                };
                Particle {
                    velocity: embed(velocity),
                    // In 3D the axial flow would be the third velocity component, which no
                    // flow here sets (a 3D case is refused).
                    axial_velocity: if D == 2 { axial } else { 0.0 },
                    boundary: site.boundary,
                    ..Particle::at_rest(site.id, site.position, rho0, mass)
                }
            }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dipole_propels_downward_and_is_antisymmetric() {
        // At the origin each vortex, at distance x₀, adds q (1 - e^{-x₀²})/x₀ towards -y.
        let v0 = lamb_oseen_dipole_velocity(0.5, 2.0, SVector::<f64, 2>::zeros());
        let expected = -2.0 * 0.5 * (1.0 - (-4.0f64).exp()) / 2.0;
        assert!(
            (v0[1] - expected).abs() < 1e-15 && v0[0].abs() < 1e-15,
            "{v0}"
        );
        let p = SVector::<f64, 2>::new(1.3, 0.7);
        let mirror = SVector::<f64, 2>::new(-1.3, 0.7);
        let (a, b) = (
            lamb_oseen_dipole_velocity(0.5, 2.0, p),
            lamb_oseen_dipole_velocity(0.5, 2.0, mirror),
        );
        assert!((a[0] + b[0]).abs() < 1e-14 && (a[1] - b[1]).abs() < 1e-14);
        // Counter-clockwise vortex at the origin: at (0, 1) the flow is q (1 - e^{-1}) to -x.
        let above = lamb_oseen_velocity(0.5, SVector::<f64, 2>::new(0.0, 1.0));
        let expected = -0.5 * (1.0 - (-1.0f64).exp());
        assert!((above[0] - expected).abs() < 1e-15 && above[1].abs() < 1e-15);
    }

    #[test]
    fn exact_vmax() {
        // The peak of (1 - e^{-s²})/s is where its derivative vanishes, e^{s²} = 1 + 2s²:
        // solved here by Newton's method (s* = 1.12091, peak 0.638173), not by the
        // function's own search of the profile.
        let mut s = 1.0f64;
        for _ in 0..50 {
            let (g, dg) = (
                (s * s).exp() - 1.0 - 2.0 * s * s,
                2.0 * s * (s * s).exp() - 4.0 * s,
            );
            s -= g / dg;
        }
        let peak = -(-s * s).exp_m1() / s;
        assert!((s - 1.12091).abs() < 1e-5 && (peak - 0.638173).abs() < 1e-6);
        // vθ(r, t) = q (1 - e^{-r²/(1+4νt)})/r: the same peak, 1/√(1+4νt) as high.
        assert!((lamb_oseen_exact_vmax(0.5, 0.0, 0.0) - 0.5 * peak).abs() < 1e-14);
        let decayed = lamb_oseen_exact_vmax(0.5, 0.01, 10.0);
        assert!((decayed - 0.5 * peak / 1.4f64.sqrt()).abs() < 1e-14);
    }
}
