#!/usr/bin/env python3
"""Renders the velocity magnitude (or another point array) of one snapshot to a PNG,
off-screen with pyvista (the paper's Figs. 3 and 7).

usage: snapshot.py RUN_DIR [--time T] [--field speed|pressure|vorticity|vx|vy] [--window 6]
                   [--levels N] -o out.png
The snapshot nearest to T (default: the last) is drawn; --window is the half-width of the
view around the origin (the dipole's core region). vorticity is the SPH vorticity of the
snapshot (diverging colours, symmetric about 0); --levels N draws N contour lines.
"""
import argparse
from pathlib import Path

import numpy as np
import pyvista

pyvista.OFF_SCREEN = True


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--time", type=float)
    parser.add_argument("--field", default="speed", choices=["speed", "pressure", "vorticity", "vx", "vy"])
    parser.add_argument("--levels", type=int, default=0)
    parser.add_argument("--window", type=float, default=6.0)
    parser.add_argument("-o", "--output", type=Path, default=Path("snapshot.png"))
    args = parser.parse_args()
    reader = pyvista.get_reader(str(args.run_dir / "particles.vtkhdf"))
    vtk_reader = reader.reader
    vtk_reader.UpdateInformation()
    times = []
    for step in range(vtk_reader.GetNumberOfSteps()):
        vtk_reader.SetStep(step)
        vtk_reader.Update()
        times.append(vtk_reader.GetTimeValue())
    step = len(times) - 1 if args.time is None else int(np.argmin([abs(t - args.time) for t in times]))
    vtk_reader.SetStep(step)
    mesh = reader.read()
    velocity = np.asarray(mesh.point_data["velocity"])
    values = {
        "speed": np.linalg.norm(velocity, axis=1),
        "pressure": np.asarray(mesh.point_data["pressure"]),
        "vx": velocity[:, 0],
        "vy": velocity[:, 1],
    }.get(args.field)
    if args.field == "vorticity":
        if "vorticity" not in mesh.point_data:
            raise SystemExit(f"{args.run_dir}: its snapshots carry no vorticity")
        values = np.asarray(mesh.point_data["vorticity"])
    mesh.point_data[args.field] = values
    w = args.window
    inside = np.all(np.abs(mesh.points[:, :2]) <= w, axis=1)
    view = mesh.extract_points(inside, adjacent_cells=False) if inside.any() else mesh
    plotter = pyvista.Plotter(off_screen=True, window_size=(900, 800))
    # A Delaunay triangulation of the particles shows the field as a continuous surface.
    surface = pyvista.PolyData(view.points).delaunay_2d()
    surface.point_data[args.field] = np.asarray(view.point_data[args.field])
    shown = np.asarray(view.point_data[args.field])
    options = {"cmap": "jet"}
    if args.field == "vorticity":
        limit = float(np.abs(shown).max()) or 1.0
        options = {"cmap": "RdBu_r", "clim": (-limit, limit)}
    plotter.add_mesh(surface, scalars=args.field, scalar_bar_args={"title": args.field}, **options)
    if args.levels > 0:
        plotter.add_mesh(surface.contour(args.levels, scalars=args.field), color="black", line_width=1)
    plotter.add_text(f"{args.run_dir.name}: {args.field} at t = {times[step]:.3f}", font_size=10)
    plotter.view_xy()
    plotter.camera.focal_point = (0.0, 0.0, 0.0)
    plotter.camera.position = (0.0, 0.0, 4 * w)
    plotter.camera.parallel_projection = True
    plotter.camera.parallel_scale = w
    plotter.screenshot(str(args.output))
    print(f"wrote {args.output} (t = {times[step]:.4f})")


if __name__ == "__main__":
    main()
