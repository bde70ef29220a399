#!/usr/bin/env python3
"""Checks that a run's particles.vtkhdf opens in pyvista with the expected arrays and times.

usage: check_output.py RUN_DIR [--times 0,1,2] [--particles N]
Exits non-zero with a message on the first problem.
"""
import argparse
import json
import sys
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("numpy", "pyvista")
import numpy as np
import pyvista


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--times", help="comma-separated expected snapshot times")
    parser.add_argument("--particles", type=int, help="expected particle count")
    args = parser.parse_args()
    path = args.run_dir / "particles.vtkhdf"
    mesh = pyvista.read(path)
    expected = {"velocity": 3, "pressure": 1, "density": 1, "vorticity": 1, "boundary": 1, "id": 1, "rank": 1}
    for name, components in expected.items():
        if name not in mesh.point_data:
            sys.exit(f"{path}: point array '{name}' missing (have {list(mesh.point_data)})")
        array = np.asarray(mesh.point_data[name])
        got = 1 if array.ndim == 1 else array.shape[1]
        if got != components:
            sys.exit(f"{path}: '{name}' has {got} components, expected {components}")
    if args.particles is not None and mesh.n_points != args.particles:
        sys.exit(f"{path}: {mesh.n_points} points, expected {args.particles}")
    reader = pyvista.get_reader(str(path))
    vtk_reader = reader.reader
    vtk_reader.UpdateInformation()
    steps = vtk_reader.GetNumberOfSteps()
    times = []
    for step in range(steps):
        vtk_reader.SetStep(step)
        snapshot = reader.read()
        times.append(vtk_reader.GetTimeValue())
        if snapshot.n_points != mesh.n_points:
            sys.exit(f"{path}: step {step} has {snapshot.n_points} points, step 0 {mesh.n_points}")
        ids = np.asarray(snapshot.point_data["id"])
        if not np.array_equal(np.sort(ids), np.arange(mesh.n_points)):
            sys.exit(f"{path}: step {step} ids are not 0..N-1")
    if args.times is not None:
        wanted = [float(t) for t in args.times.split(",")]
        if len(wanted) != len(times) or not np.allclose(wanted, times, atol=1e-9):
            sys.exit(f"{path}: snapshot times {times}, expected {wanted}")
    summary = json.loads((args.run_dir / "summary.json").read_text())
    print(f"ok: {path}: {mesh.n_points} points, {steps} steps at t = {times}, "
          f"arrays {sorted(mesh.point_data)}, summary steps {summary['steps']}")


if __name__ == "__main__":
    main()
