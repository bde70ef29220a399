#!/usr/bin/env python3
"""The particle-scale part of a snapshot's velocity: how far each particle's velocity is
from a linear fit through its neighbours' within 2.5 Δp (least squares, the particle
included). A smooth field leaves only the fit's own error, O(Δp²) times the curvature;
particle noise (disorder, a growing instability) adds to it. Sampled on the fluid
particles within --radius of --centre (default: the origin and 4.5, the dipole's region;
a vortex's core with its centroid and 0.5).

usage: particle_noise.py RUN_DIR --spacing DP [--time T ...] [--centre X Y] [--radius 4.5]
                         [--sample 3000]
Prints, for each snapshot nearest to each T (default: every snapshot), the rms and the
largest deviation |v - fit|, and the largest |v|.
"""
import argparse
import math

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy", "pyvista")
import numpy as np

import snapshot


def deviations(points, velocity, spacing, centres):
    """|v - linear fit| at each of the particles `centres` (indices into points)."""
    reach = 2.5 * spacing
    cells = {}
    keys = np.floor(points / reach).astype(np.int64)
    for index, key in enumerate(map(tuple, keys)):
        cells.setdefault(key, []).append(index)
    out = np.empty(len(centres))
    for k, a in enumerate(centres):
        cx, cy = keys[a]
        near = [b for dx in (-1, 0, 1) for dy in (-1, 0, 1) for b in cells.get((cx + dx, cy + dy), ())]
        near = np.asarray(near)
        offsets = points[near] - points[a]
        near = near[np.einsum("ij,ij->i", offsets, offsets) < reach * reach]
        design = np.c_[np.ones(len(near)), points[near] - points[a]]
        fit, *_ = np.linalg.lstsq(design, velocity[near], rcond=None)
        out[k] = np.linalg.norm(velocity[a] - fit[0])
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--spacing", type=float, required=True, help="the initial particle spacing Δp")
    parser.add_argument("--time", type=float, nargs="*", help="snapshot times (default: all)")
    parser.add_argument("--centre", type=float, nargs=2, default=[0.0, 0.0], metavar=("X", "Y"))
    parser.add_argument("--radius", type=float, default=4.5)
    parser.add_argument("--sample", type=int, default=3000)
    args = parser.parse_args()
    if not (args.spacing > 0 and math.isfinite(args.spacing)):
        parser.error("--spacing must be a positive number")
    rng = np.random.default_rng(0)
    print("| t | rms \\|v − fit\\| | largest \\|v − fit\\| | largest \\|v\\| |")
    print("|---|---|---|---|")
    for mesh, at in snapshot.snapshots(args.run_dir, args.time or None):
        points = np.asarray(mesh.points)[:, :2]
        velocity = np.asarray(mesh.point_data["velocity"])[:, :2]
        fluid = np.asarray(mesh.point_data["boundary"]) == 0
        inside = np.flatnonzero(fluid & (np.linalg.norm(points - np.asarray(args.centre), axis=1) < args.radius))
        if len(inside) == 0:
            raise SystemExit(f"no fluid particle within {args.radius} of {args.centre} at t = {at:g}")
        centres = rng.choice(inside, min(args.sample, len(inside)), replace=False)
        d = deviations(points, velocity, args.spacing, centres)
        speed = np.linalg.norm(velocity[fluid], axis=1).max()
        print(f"| {at:g} | {math.sqrt((d * d).mean()):.3e} | {d.max():.3e} | {speed:.4f} |")


if __name__ == "__main__":
    main()
