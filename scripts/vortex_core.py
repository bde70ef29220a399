#!/usr/bin/env python3
"""Whether a vortex keeps its core: for each snapshot, the fluid particles within --core
of the centre and the mean radial velocity v·r̂ of the particles in the annulus
--annulus R1 R2 (r̂ from the centre; for a vortex at rest, as the velocity is not taken
relative to the centre's). An axisymmetric vortex has no radial flow; a core emptied by
the tensile instability shows a falling count and a growing outward mean, while vmax may
still look right.

usage: vortex_core.py RUN_DIR [--centre X Y] [--core 0.5] [--annulus 0.5 1.0] [--time T ...]
The centre is fixed (default: the origin, the isolated vortex's). Prints one markdown row
per snapshot: t, the core's particle count, the annulus's count and mean radial velocity.
"""
import argparse
import math

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy", "pyvista")
import numpy as np

import snapshot


def core_measures(points, velocity, centre, core, annulus):
    """(particles within `core`, particles in `annulus`, their mean radial velocity)."""
    offsets = points - centre
    radius = np.linalg.norm(offsets, axis=1)
    inner = int((radius < core).sum())
    ring = (radius >= annulus[0]) & (radius < annulus[1])
    if not ring.any():
        return inner, 0, math.nan
    radial = np.einsum("ij,ij->i", velocity[ring], offsets[ring]) / radius[ring]
    return inner, int(ring.sum()), float(radial.mean())


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--centre", type=float, nargs=2, default=[0.0, 0.0], metavar=("X", "Y"))
    parser.add_argument("--core", type=float, default=0.5, help="radius of the core counted")
    parser.add_argument("--annulus", type=float, nargs=2, default=[0.5, 1.0], metavar=("R1", "R2"))
    parser.add_argument("--time", type=float, nargs="*", help="snapshot times (default: all)")
    args = parser.parse_args()
    if not (args.core > 0 and math.isfinite(args.core)):
        parser.error("--core must be a positive number")
    if not (0 <= args.annulus[0] < args.annulus[1] and math.isfinite(args.annulus[1])):
        parser.error("--annulus needs 0 <= R1 < R2")
    centre = np.asarray(args.centre)
    print("| t | particles in r < core | particles in annulus | mean radial velocity |")
    print("|---|---|---|---|")
    for mesh, at in snapshot.snapshots(args.run_dir, args.time or None):
        fluid = np.asarray(mesh.point_data["boundary"]) == 0
        points = np.asarray(mesh.points)[fluid, :2]
        velocity = np.asarray(mesh.point_data["velocity"])[fluid, :2]
        inner, ring, radial = core_measures(points, velocity, centre, args.core, args.annulus)
        print(f"| {at:g} | {inner} | {ring} | {radial:.3e} |")


if __name__ == "__main__":
    main()
