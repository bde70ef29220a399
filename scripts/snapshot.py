#!/usr/bin/env python3
"""Renders the velocity magnitude (or another point array) of one snapshot to a PNG,
off-screen with pyvista (the paper's Figs. 3 and 7).

usage: snapshot.py RUN_DIR [--time T] [--field speed|pressure|vorticity|axial|vx|vy]
                   [--window 6] [--levels N] -o out.png
The snapshot nearest to T (default: the last) is drawn; --window is the half-width of the
view around the origin (the dipole's core region). vorticity is the SPH vorticity of the
snapshot (diverging colours, symmetric about 0); axial the third velocity component;
--levels N draws N contour lines.
"""
import argparse
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy", "pyvista")
import numpy as np
import pyvista

pyvista.OFF_SCREEN = True


def _reader(run_dir):
    reader = pyvista.get_reader(str(Path(run_dir) / "particles.vtkhdf"))
    reader.reader.UpdateInformation()
    return reader


def _times(reader):
    vtk_reader = reader.reader
    times = []
    for step in range(vtk_reader.GetNumberOfSteps()):
        vtk_reader.SetStep(step)
        vtk_reader.Update()
        times.append(vtk_reader.GetTimeValue())
    return times


def snapshot_times(run_dir):
    """The times of the run's snapshots."""
    return _times(_reader(run_dir))


def snapshots(run_dir, times=None):
    """Yields (mesh, time) of the snapshot nearest to each of `times` (None in it: the
    last), or of every snapshot by default, from one reader: the index and the snapshots'
    times are read once, not once per snapshot. Each mesh is the reader's output, valid
    until the next is read."""
    reader = _reader(run_dir)
    stored = _times(reader)
    if times is None:
        steps = range(len(stored))
    else:
        steps = [len(stored) - 1 if t is None else int(np.argmin([abs(s - t) for s in stored])) for t in times]
    for step in steps:
        reader.reader.SetStep(step)
        yield reader.read(), stored[step]


def read_snapshot(run_dir, time=None):
    """The snapshot nearest to `time` (default: the last) and its time."""
    return next(snapshots(run_dir, [time]))


def field_values(mesh, field):
    """The values of `field` (speed, pressure, vorticity, axial, vx, vy) on a snapshot."""
    velocity = np.asarray(mesh.point_data["velocity"])
    if field in ("speed", "vx", "vy", "axial"):
        return {"speed": np.linalg.norm(velocity[:, :2], axis=1), "vx": velocity[:, 0],
                "vy": velocity[:, 1], "axial": velocity[:, 2]}[field]
    if field not in mesh.point_data:
        raise SystemExit(f"the snapshots carry no {field}")
    return np.asarray(mesh.point_data[field])


def render(run_dir, output, field="speed", time=None, window=6.0, levels=0, clim=None, title=None):
    """Draws one field of a snapshot around the origin to a PNG; returns the snapshot's
    time. `levels`: a number of contour lines, or a list of their values."""
    mesh, at = read_snapshot(run_dir, time)
    mesh.point_data[field] = field_values(mesh, field)
    w = window
    inside = np.all(np.abs(mesh.points[:, :2]) <= w, axis=1)
    view = mesh.extract_points(inside, adjacent_cells=False) if inside.any() else mesh
    plotter = pyvista.Plotter(off_screen=True, window_size=(1000, 820))
    plotter.set_background("white")
    # A Delaunay triangulation of the particles shows the field as a continuous surface.
    surface = pyvista.PolyData(view.points).delaunay_2d()
    shown = np.asarray(view.point_data[field])
    surface.point_data[field] = shown
    options = {"cmap": "jet"}
    if field == "vorticity":
        limit = float(np.abs(shown).max()) or 1.0
        options = {"cmap": "RdBu_r", "clim": (-limit, limit)}
    if clim is not None:
        options["clim"] = clim
    # The colour bar right of the field and the title above it, black on white, so that
    # neither covers the flow.
    bar = {"title": field, "color": "black", "vertical": True, "position_x": 0.86, "position_y": 0.12,
           "height": 0.72, "width": 0.05, "fmt": "%.3g", "title_font_size": 16, "label_font_size": 14}
    plotter.add_mesh(surface, scalars=field, scalar_bar_args=bar, **options)
    if (isinstance(levels, int) and levels > 0) or (not isinstance(levels, int) and len(levels) > 0):
        plotter.add_mesh(surface.contour(levels, scalars=field), color="black", line_width=1)
    plotter.add_text(title or f"{Path(run_dir).name}: {field} at t = {at:.3f}", font_size=10, color="black",
                     position="upper_left")
    plotter.view_xy()
    # The field [-w, w]² in the left 80% of the picture, a margin above for the title.
    centre = (0.2 * w, 0.06 * w, 0.0)
    plotter.camera.focal_point = centre
    plotter.camera.position = (centre[0], centre[1], 4 * w)
    plotter.camera.parallel_projection = True
    plotter.camera.parallel_scale = 1.1 * w
    plotter.screenshot(str(output))
    return at


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--time", type=float)
    parser.add_argument("--field", default="speed", choices=["speed", "pressure", "vorticity", "axial", "vx", "vy"])
    parser.add_argument("--levels", type=int, default=0)
    parser.add_argument("--window", type=float, default=6.0)
    parser.add_argument("-o", "--output", type=Path, default=Path("snapshot.png"))
    args = parser.parse_args()
    at = render(args.run_dir, args.output, args.field, args.time, args.window, args.levels)
    print(f"wrote {args.output} (t = {at:.4f})")


if __name__ == "__main__":
    main()
