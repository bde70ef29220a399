#!/usr/bin/env python3
"""Opens the snapshots of run directories as a user would, with h5py and with pyvista,
and prints how many each holds (one line per directory: DIR STEPS); exits 1 with the
reason if any cannot be read whole.

For each directory: particles.vtkhdf opens with h5py, every dataset under /VTKHDF reads
whole (the point arrays through their links to particles/), and NSteps matches the
step arrays; pyvista's reader sees as many steps, and every step has the particle ids
0..N-1 and finite positions and velocities. particles.hdf.series (ParaView's file series)
lists the index's snapshot files with their times, all of them or all but the last (it is
written after the index), each a file of one step at that time that pyvista opens.

usage: check_snapshots.py RUN_DIR [RUN_DIR ...]
"""
import sys
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("h5py", "numpy", "pyvista")
import json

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


def series_with_pyvista(index, steps):
    """The entries of the file series beside `index`, checked against its `steps`."""
    path = index.with_suffix(".hdf.series")
    if not path.exists():
        if steps > 0:
            raise ValueError(f"{path.name} is missing")
        return 0
    with open(path) as f:
        files = json.load(f)["files"]
    with h5py.File(index, "r") as f:
        times = f["VTKHDF/Steps/Values"][:steps]
        counts = f["VTKHDF/NumberOfPoints"][:steps]
    if len(files) not in (steps, steps - 1):
        raise ValueError(f"{path.name} lists {len(files)} snapshots, the index {steps}")
    for k, entry in enumerate(files):
        if entry["name"] != f"particles/{k:06d}.vtkhdf" or entry["time"] != times[k]:
            raise ValueError(f"{path.name}: entry {k} is {entry}, the index's t = {times[k]!r}")
        file = path.parent / entry["name"]
        with h5py.File(file, "r") as f:
            own = list(f["VTKHDF/Steps/Values"][()])
        if own != [times[k]]:
            raise ValueError(f"{entry['name']}: times {own}, listed {times[k]!r}")
        if pyvista.read(str(file)).n_points != counts[k]:
            raise ValueError(f"{entry['name']}: not the index's {counts[k]} particles")
    return len(files)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for run_dir in sys.argv[1:]:
        path = Path(run_dir) / "particles.vtkhdf"
        try:
            with_h5py = steps_with_h5py(path)
            with_pyvista = steps_with_pyvista(path) if with_h5py > 0 else 0
            series_with_pyvista(path, with_h5py)
        except Exception as error:  # every failure is reported with its file
            sys.exit(f"{path}: {type(error).__name__}: {error}")
        if with_h5py != with_pyvista:
            sys.exit(f"{path}: h5py sees {with_h5py} steps, pyvista {with_pyvista}")
        print(run_dir, with_h5py)


if __name__ == "__main__":
    main()
