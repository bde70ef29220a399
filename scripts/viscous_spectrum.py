#!/usr/bin/env python3
"""Can a viscous term feed the flow? The largest energy growth rate that each model's
discrete operator allows on a snapshot's particles.

The viscous term is linear in the velocities, Π = L v, and changes the kinetic energy
E = ½ vᵀMv at the rate dE/dt = vᵀ M L v. The largest value of that rate over all
velocity fields, relative to 2E, is the largest eigenvalue λ of the symmetric part of ML
against M. A dissipative operator has λ ≤ 0: no velocity field gains energy from it.
Morris's term (eq. 11) has a negative pair weight for every pair (its kernel gradient
factor G = W'/r < 0), so λ ≤ 0 on any particle set; so does Monaghan-Cleary-Gingold's
(eq. 10), whose weight is G (v·r)r/r². Takeda's (eq. 13) weighs a pair by
−ν V (∇²W + G/3), which for the Gaussian is positive for r < 1.08 h: the nearest
neighbours (r ≈ Δp = h/1.33) anti-diffuse, and only the sum over the farther ones,
exact for a smooth field on a regular lattice, makes it a Laplacian. On a disordered set
λ can be positive, and the velocity field of that eigenvector, particle-scale noise,
grows as exp(λ t) under the viscous term alone.

The operator is taken over the fluid particles within --radius of --centre, with the
others' velocities held at zero (a principal submatrix: its λ bounds the whole set's
from below, so λ > 0 here proves λ > 0 for the run). Gaussian kernel, support 3h, 2D.

usage: viscous_spectrum.py RUN_DIR [--time T ...] [--centre X Y] [--radius 6]
                           [--models takeda,morris,monaghan_cleary] [--iterations 120]
                           [--csv OUT.csv]
Prints a Markdown table: t, model, particles, λ (1/time), λ·(14 − t), and the most
negative eigenvalue for scale. h and ν are read from the run's summary.json.
"""
import argparse
import csv
import json
import math
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy", "pyvista")
import numpy as np

import snapshot


def pairs_within(points, reach):
    """Index pairs (a, b), a != b, closer than `reach` (both orders)."""
    keys = np.floor(points / reach).astype(np.int64)
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    cells = {}
    for index in order:
        cells.setdefault((keys[index, 0], keys[index, 1]), []).append(index)
    cells = {key: np.asarray(members) for key, members in cells.items()}
    first, second = [], []
    for (cx, cy), members in cells.items():
        near = [cells.get((cx + dx, cy + dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
        near = np.concatenate([n for n in near if n is not None])
        a = np.repeat(members, len(near))
        b = np.tile(near, len(members))
        offset = points[a] - points[b]
        keep = (a != b) & (np.einsum("ij,ij->i", offset, offset) < reach * reach)
        first.append(a[keep])
        second.append(b[keep])
    return np.concatenate(first), np.concatenate(second)


def couplings(model, r, volume_b, rho_a, rho_b, mass_b, h, nu):
    """The pair coupling C = iso I + rad r rᵀ of `model` (as src/physics/viscosity.rs)."""
    w = np.exp(-((r / h) ** 2)) / (math.pi * h * h)
    g = -2.0 * w / (h * h)  # G = W'/r
    dg = 4.0 * r * w / h**4  # dG/dr
    if model == "morris":
        return mass_b * (rho_a + rho_b) * nu / (rho_a * rho_b) * g, np.zeros_like(r)
    if model == "monaghan_cleary":
        return np.zeros_like(r), 8.0 * nu * volume_b * g / (r * r)
    if model == "takeda":
        scale = -nu * volume_b
        return scale * (r * dg + 2.0 * g + g / 3.0), scale * dg / (3.0 * r)
    raise SystemExit(f"unknown model {model}")


def operator(points, mass, density, inside, pairs, h, nu, model):
    """ML's entries (rows, cols, values) over the 2 components of the particles `inside`,
    from the `pairs` within the kernel's support whose first particle is inside."""
    a, b = pairs
    offset = points[a] - points[b]
    r = np.linalg.norm(offset, axis=1)
    iso, rad = couplings(model, r, mass[b] / density[b], density[a], density[b], mass[b], h, nu)
    rows, cols, values = [], [], []
    for alpha in range(2):
        for beta in range(2):
            block = mass[a] * (iso * (alpha == beta) + rad * offset[:, alpha] * offset[:, beta])
            row = 2 * inside[a] + alpha
            rows += [row]
            cols += [2 * inside[a] + beta]
            values += [block]
            # −C vᵦ, where b's velocity is free (inside the region).
            free = inside[b] >= 0
            rows += [row[free]]
            cols += [2 * inside[b][free] + beta]
            values += [-block[free]]
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(values)


def extreme_eigenvalues(rows, cols, values, mass2, iterations, seed=0):
    """Largest and smallest eigenvalue of M^-½ sym(ML) M^-½ (Lanczos, full
    reorthogonalisation)."""
    n = len(mass2)
    scale = 1.0 / np.sqrt(mass2)

    def apply(x):
        y = x * scale
        forward = np.bincount(rows, values * y[cols], minlength=n)
        backward = np.bincount(cols, values * y[rows], minlength=n)
        return 0.5 * (forward + backward) * scale

    rng = np.random.default_rng(seed)
    basis = np.empty((iterations + 1, n))
    q = rng.standard_normal(n)
    basis[0] = q / np.linalg.norm(q)
    alphas, betas = [], []
    for k in range(iterations):
        w = apply(basis[k])
        alphas.append(basis[k] @ w)
        w -= basis[: k + 1].T @ (basis[: k + 1] @ w)
        w -= basis[: k + 1].T @ (basis[: k + 1] @ w)
        beta = np.linalg.norm(w)
        if beta < 1e-14:
            break
        betas.append(beta)
        basis[k + 1] = w / beta
    m = len(alphas)
    tridiagonal = np.diag(alphas) + np.diag(betas[: m - 1], 1) + np.diag(betas[: m - 1], -1)
    ritz = np.linalg.eigvalsh(tridiagonal)
    return ritz[-1], ritz[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--time", type=float, nargs="*")
    parser.add_argument("--centre", type=float, nargs=2, default=[0.0, 0.0], metavar=("X", "Y"))
    parser.add_argument("--radius", type=float, default=6.0)
    parser.add_argument("--models", default="takeda,morris,monaghan_cleary")
    parser.add_argument("--iterations", type=int, default=120)
    parser.add_argument("--end", type=float, default=14.0, help="the run's end time, for λ·(end − t)")
    parser.add_argument("--csv", help="also write the rows (run,time,model,particles,lambda_max,lambda_min)")
    args = parser.parse_args()
    if not (args.radius > 0 and args.iterations > 1):
        parser.error("--radius must be positive and --iterations above 1")
    summary = json.loads((Path(args.run_dir) / "summary.json").read_text())
    h, nu = summary["h"], summary["nu"]
    rows_out = []
    print("| t | model | particles | λ max (1/time) | λ max · (end − t) | λ min (1/time) |")
    print("|---|---|---|---|---|---|")
    for mesh, at in snapshot.snapshots(args.run_dir, args.time or None):
        points = np.asarray(mesh.points)[:, :2]
        mass = np.asarray(mesh.point_data["mass"])
        density = np.asarray(mesh.point_data["density"])
        boundary = np.asarray(mesh.point_data["boundary"]).astype(bool)
        distance = np.linalg.norm(points - np.asarray(args.centre), axis=1)
        chosen = (~boundary) & (distance < args.radius)
        inside = np.full(len(points), -1)
        inside[chosen] = np.arange(chosen.sum())
        mass2 = np.repeat(mass[chosen], 2)
        # Only the pairs of the particles inside and their neighbours.
        near = distance < args.radius + 3.0 * h
        index = np.flatnonzero(near)
        a, b = pairs_within(points[near], 3.0 * h)
        a, b = index[a], index[b]
        keep = inside[a] >= 0
        pairs = (a[keep], b[keep])
        for model in args.models.split(","):
            rows, cols, values = operator(points, mass, density, inside, pairs, h, nu, model)
            top, bottom = extreme_eigenvalues(rows, cols, values, mass2, args.iterations)
            print(f"| {at:g} | {model} | {chosen.sum()} | {top:.4g} | {top * (args.end - at):.3g} | {bottom:.4g} |")
            rows_out.append([Path(args.run_dir).name, f"{at:g}", model, int(chosen.sum()), f"{top:.5g}", f"{bottom:.5g}"])
    if args.csv:
        with open(args.csv, "w", newline="") as out:
            writer = csv.writer(out)
            writer.writerow(["run", "time", "model", "particles", "lambda_max", "lambda_min"])
            writer.writerows(rows_out)


if __name__ == "__main__":
    main()
