#!/usr/bin/env python3
"""Each viscous term's answer to a pure strain on the ring lattice, where the exact
viscous term is zero: an evaluation in NumPy, independent of the Rust code, of eqs. (10),
(11) and (13) with the Gaussian kernel, unit density and the lattice's volumes Δp².

usage: scripts/lattice_strain.py [--rings 63,126,186,252] [--h-over-dx 1.33,1.8] [--flow vortex]

The velocity is v = s (x, -y) with s = vmax/r at the Lamb-Oseen vortex's peak (0.285:
the size of the vortex's own strain there). A term that is consistent to first order
gives zero for any linear field; what it gives instead, at the particles of
0.9 <= r < 1.35 (where the vortex's vmax sits), is printed as the rms of its magnitude
relative to the rms of the vortex's exact viscous acceleration there, 4 nu q r exp(-r²)
(q = 0.5, Re = 100). On a lattice whose neighbourhoods are symmetric every term gives
zero; on the ring lattice (ring k holds round(2 pi k) particles) they are not, and a term
that projects the velocity difference on the separation (eq. 10) answers the strain
through the neighbourhoods' third moments.

--flow vortex evaluates the same forms on the Lamb-Oseen vortex at t = 0 instead and
prints their swirl error at 0.9 <= r < 1.35 (least squares against the exact term), the
number `scripts/validate --suite operators` measures from the Rust code's first step.
"""
import argparse
import math

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy")
import numpy as np  # noqa: E402

NU, Q = math.pi / 100, 0.5


def ring_lattice(rings, radius=20.0):
    """The lattice of src/physics/lattice.rs: a particle at the centre, ring k at k Δp with
    round(2 pi k) equally spaced particles."""
    spacing = radius / rings
    points = [np.zeros((1, 2))]
    for k in range(1, rings + 1):
        angles = 2 * math.pi * np.arange(round(2 * math.pi * k)) / round(2 * math.pi * k)
        points.append(k * spacing * np.stack([np.cos(angles), np.sin(angles)], 1))
    return np.concatenate(points), spacing


def pair_terms(model, r_ab, v_ab, h, volume):
    """Σ_b of one particle's viscous pair terms (ρ = 1, m = V), the forms of src/physics/viscosity.rs."""
    r2 = (r_ab ** 2).sum(1)
    g = -2 / (math.pi * h ** 4) * np.exp(-r2 / h ** 2)  # W'/r of the 2D Gaussian
    if model == "morris":  # eq. (11): 2 ν V G v_ab
        return ((2 * NU * volume * g)[:, None] * v_ab).sum(0)
    if model == "monaghan_cleary":  # eq. (10): 2(d+2) ν V G (v_ab·r_ab)/r² r_ab
        return ((8 * NU * volume * g * (v_ab * r_ab).sum(1) / r2)[:, None] * r_ab).sum(0)
    r = np.sqrt(r2)  # eq. (13): -ν V [(r G' + d G + G/3) v_ab + G'/(3r) (r_ab·v_ab) r_ab]
    dg = g * (-2 * r / h ** 2)
    isotropic = -NU * volume * (r * dg + 2 * g + g / 3)
    radial = -NU * volume * dg / (3 * r) * (v_ab * r_ab).sum(1)
    return (isotropic[:, None] * v_ab + radial[:, None] * r_ab).sum(0)


def exact_swirl_rate(r, nu=NU, q=Q):
    """dv_theta/dt of the Lamb-Oseen vortex (core radius 1) at t = 0: -4 nu q r exp(-r^2)
    (2 nu Gamma / pi with Gamma = 2 pi q)."""
    return -4 * nu * q * r * np.exp(-r * r)


def polar_components(x, acceleration):
    """r and the swirl and radial components of `acceleration` at the points x (r > 0)."""
    r = np.hypot(x[:, 0], x[:, 1])
    swirl = (acceleration[:, 1] * x[:, 0] - acceleration[:, 0] * x[:, 1]) / r
    radial = (acceleration * x).sum(1) / r
    return r, swirl, radial


def swirl_error(r, swirl, nu=NU, q=Q):
    """The relative error of the swirl components `swirl` at radii r, least squares
    against the exact profile."""
    exact = exact_swirl_rate(r, nu, q)
    return (swirl * exact).sum() / (exact ** 2).sum() - 1


def strain(p):
    """v = s (x, -y), s = vmax/r at the vortex's peak."""
    return 0.5 * 0.6382 / 1.1209 * np.stack([p[:, 0], -p[:, 1]], 1)


def vortex(p):
    """The Lamb-Oseen vortex at t = 0: v_theta = q (1 - exp(-r^2))/r."""
    r2 = np.maximum((p ** 2).sum(1), 1e-300)  # the centre particle: v = 0
    return np.stack([-p[:, 1], p[:, 0]], 1) * (Q * -np.expm1(-r2) / r2)[:, None]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rings", default="63,126,186,252")
    parser.add_argument("--h-over-dx", default="1.33,1.8")
    parser.add_argument("--flow", choices=["strain", "vortex"], default="strain")
    args = parser.parse_args()
    models = ["morris", "monaghan_cleary", "takeda"]
    print("| h/dx | nr | " + " | ".join(models) + " |")
    print("|---|---|" + "---|" * len(models))
    for ratio in [float(k) for k in args.h_over_dx.split(",")]:
        for rings in [int(n) for n in args.rings.split(",")]:
            x, spacing = ring_lattice(rings)
            h = ratio * spacing
            r = np.hypot(x[:, 0], x[:, 1])
            near = x[r < 1.35 + 3 * h]  # every neighbour of the particles below
            peak = np.where((r >= 0.9) & (r < 1.35))[0]
            velocity = vortex if args.flow == "vortex" else strain
            exact = exact_swirl_rate(r[peak])
            cells = []
            for model in models:
                answers = []
                for a in peak:
                    d2 = ((near - x[a]) ** 2).sum(1)
                    b = near[(d2 < 9 * h * h) & (d2 > 0)]
                    answers.append(pair_terms(model, x[a] - b, velocity(x[a:a + 1]) - velocity(b), h, spacing ** 2))
                answers = np.array(answers)
                if args.flow == "vortex":
                    _, swirl, _ = polar_components(x[peak], answers)
                    cells.append(f"{100 * swirl_error(r[peak], swirl):+.3f}%")
                else:
                    cells.append(f"{math.sqrt((answers ** 2).sum(1).mean() / (exact ** 2).mean()):.4f}")
            print(f"| {ratio:g} | {rings} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
