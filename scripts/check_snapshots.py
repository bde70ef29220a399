#!/usr/bin/env python3
"""Opens the snapshots of run directories as a user would, with h5py and with pyvista,
and prints how many each holds (one line per directory: DIR STEPS); exits 1 with the
reason if any cannot be read whole.

For each directory: particles.vtkhdf opens with h5py, every dataset under /VTKHDF reads
whole (the point arrays through their links to particles/), and NSteps matches the
step arrays; pyvista's reader sees as many steps, and every step has the particle ids
0..N-1 and finite positions and velocities.

usage: check_snapshots.py RUN_DIR [RUN_DIR ...]
"""
import sys
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("h5py", "numpy", "pyvista")
import h5py
import numpy as np
import pyvista


def steps_with_h5py(path):
    with h5py.File(path, "r") as f:
        root = f["VTKHDF"]
        steps = int(root["Steps"].attrs["NSteps"])
        datasets = []
        root.visititems(lambda name, obj: datasets.append(obj) if isinstance(obj, h5py.Dataset) else None)
        for dataset in datasets:
            values = dataset[()]
            if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
                raise ValueError(f"{dataset.name} holds non-finite values")
        for name in ("Values", "PointOffsets", "PartOffsets", "NumberOfParts"):
            if len(root["Steps"][name]) != steps:
                raise ValueError(f"Steps/{name} has {len(root['Steps'][name])} entries, NSteps {steps}")
        if len(root["NumberOfPoints"]) != steps:
            raise ValueError("NumberOfPoints does not have one entry per step")
        rows = int(np.sum(root["NumberOfPoints"][()]))
        if root["Points"].shape[0] != rows:
            raise ValueError(f"Points has {root['Points'].shape[0]} rows, the steps {rows}")
        return steps


def steps_with_pyvista(path):
    reader = pyvista.get_reader(str(path))
    vtk_reader = reader.reader
    vtk_reader.UpdateInformation()
    steps = vtk_reader.GetNumberOfSteps()
    for step in range(steps):
        vtk_reader.SetStep(step)
        mesh = reader.read()
        ids = np.asarray(mesh.point_data["id"])
        if not np.array_equal(np.sort(ids), np.arange(mesh.n_points)):
            raise ValueError(f"step {step}: ids are not 0..N-1")
        for values in (np.asarray(mesh.points), np.asarray(mesh.point_data["velocity"])):
            if not np.all(np.isfinite(values)):
                raise ValueError(f"step {step}: non-finite positions or velocities")
    return steps


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for run_dir in sys.argv[1:]:
        path = Path(run_dir) / "particles.vtkhdf"
        try:
            with_h5py = steps_with_h5py(path)
            with_pyvista = steps_with_pyvista(path) if with_h5py > 0 else 0
        except Exception as error:  # every failure is reported with its file
            sys.exit(f"{path}: {type(error).__name__}: {error}")
        if with_h5py != with_pyvista:
            sys.exit(f"{path}: h5py sees {with_h5py} steps, pyvista {with_pyvista}")
        print(run_dir, with_h5py)


if __name__ == "__main__":
    main()
