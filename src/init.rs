//! The initial flows of section IV on the ring lattice ([`crate::lattice`]).
use nalgebra::SVector;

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

/// The case's initial particles of this rank, before decomposition: rank r takes the
/// lattice sites with id ≡ r (mod ranks); the first migration sorts them out. The ring
/// lattice and its flows are planar: in D > 2 they lie in the plane of the first two
/// axes (the case refuses D = 3 until a 3D lattice exists).
pub fn initial_particles<const D: usize>(
    case: &crate::case::Case,
    rank: usize,
    ranks: usize,
) -> crate::particles::Particles<D> {
    use crate::case::FlowKind;
    use crate::particles::{Particle, Particles};
    let lattice = case.lattice();
    let rho0 = case.flow.density;
    let mass = rho0 * lattice.spacing() * lattice.spacing();
    let (q, x0, w) = (
        case.flow.swirl,
        case.flow.half_separation,
        case.flow.axial_velocity,
    );
    let kind = case.flow_kind();
    let embed = |v: SVector<f64, 2>| {
        SVector::<f64, D>::from_fn(|axis, _| v.get(axis).copied().unwrap_or(0.0))
    };
    Particles::from_particles(
        lattice
            // The sites crate::decomp::initial_rank gives this rank.
            .sites_of(rank, ranks)
            .map(|site| {
                let x = site.position;
                let (velocity, axial) = match kind {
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
                    FlowKind::Still => (SVector::<f64, 2>::zeros(), 0.0),
                };
                Particle {
                    velocity: embed(velocity),
                    // The ring lattice is planar: in 3D the axial flow is the third
                    // component of the velocity, which no flow here sets.
                    axial_velocity: if D == 2 { axial } else { 0.0 },
                    boundary: site.boundary,
                    ..Particle::at_rest(site.id, embed(x), rho0, mass)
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
