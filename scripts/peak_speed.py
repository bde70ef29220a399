#!/usr/bin/env python3
"""The peak of |v| between the particles: vmax in diagnostics.csv is the largest particle
speed, which is below the flow's peak by how far the nearest particle sits from it (for
a peak of curvature k, about k d²/2 at a distance d). For each snapshot this fits a
quadratic in (x, y) to the speed of the fluid particles within --radius spacings of the
fastest one (least squares) and takes its maximum: the peak of the field the particles
sample, free of where they sit. The fit holds while the radius is small against the
peak's width (the core size, about 1 in the Re = 100 dipole): at a coarse spacing it
flattens the peak, and a fitted peak below the largest particle speed is flagged.

usage: peak_speed.py RUN_DIR [--radius 3.25] [--reference CSV]
Prints one markdown row per snapshot after t = 0: t, the largest particle speed, the
fitted peak and where it is, and, where the reference (data/reference/) covers t, both
as errors against its vmax.
"""
import argparse
import json
import sys
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy", "pyvista")
import numpy as np

import snapshot
from compare_reference import REFERENCE, interpolate, read_csv


def fitted_peak(points, speed):
    """(peak value, its position) of the least-squares quadratic through `speed` at
    `points` (n × 2, n ≥ 6), taken about the first point; None when the fit has no
    maximum (its Hessian is not negative definite)."""
    d = points - points[0]
    basis = np.column_stack([np.ones(len(d)), d[:, 0], d[:, 1], d[:, 0] ** 2, d[:, 0] * d[:, 1], d[:, 1] ** 2])
    c, *_ = np.linalg.lstsq(basis, speed, rcond=None)
    hessian = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    if np.any(np.linalg.eigvalsh(hessian) >= 0):
        return None
    gradient = c[1:3]
    offset = np.linalg.solve(hessian, -gradient)
    return c[0] + 0.5 * gradient @ offset, points[0] + offset


def peak_of_snapshot(mesh, radius):
    """(largest particle speed, fitted peak or None, its position or None, particles fitted)."""
    points = np.asarray(mesh.points)[:, :2]
    speed = np.linalg.norm(np.asarray(mesh.point_data["velocity"])[:, :2], axis=1)
    fluid = np.asarray(mesh.point_data["boundary"]) == 0
    points, speed = points[fluid], speed[fluid]
    fastest = int(np.argmax(speed))
    distance = np.linalg.norm(points - points[fastest], axis=1)
    near = np.flatnonzero(distance < radius)
    near = np.concatenate([[fastest], near[near != fastest]])  # the fit is taken about it
    fit = fitted_peak(points[near], speed[near]) if len(near) >= 6 else None
    peak, where = fit if fit is not None else (None, None)
    return speed[fastest], peak, where, len(near)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--radius", type=float, default=3.25, help="fit radius in particle spacings")
    parser.add_argument("--reference", type=Path, default=REFERENCE)
    args = parser.parse_args()
    spacing = json.loads((args.run_dir / "summary.json").read_text())["spacing"]
    reference = read_csv(args.reference) if args.reference.exists() else None
    print("| t | largest particle speed | fitted peak | peak at (x, y) | particles fitted "
          "| particle max − ref | fitted peak − ref |")
    print("|---|---|---|---|---|---|---|")
    for mesh, at in snapshot.snapshots(args.run_dir):
        if at == 0:
            continue
        largest, peak, where, fitted = peak_of_snapshot(mesh, args.radius * spacing)
        ref = interpolate(reference["t"], reference["vmax"], at) if reference else None
        peak_text = "-" if peak is None else f"{peak:.5f}"
        where_text = "-" if where is None else f"({where[0]:+.3f}, {where[1]:+.3f})"
        errors = ["-", "-"]
        if ref is not None:
            errors[0] = f"{100 * (largest / ref - 1):+.3f}%"
            if peak is not None:
                errors[1] = f"{100 * (peak / ref - 1):+.3f}%"
        print(f"| {at:g} | {largest:.5f} | {peak_text} | {where_text} | {fitted} | {errors[0]} | {errors[1]} |")
        if peak is not None and peak < largest:
            print(f"peak_speed: at t = {at:g} the fitted peak is below the largest particle speed: "
                  f"{args.radius:g} spacings is too wide for the peak", file=sys.stderr)


if __name__ == "__main__":
    main()
