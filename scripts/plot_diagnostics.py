#!/usr/bin/env python3
"""Plots vmax(t) and y_v(t) (eq. 17) of one or several runs to a PNG (the paper's Figs. 6, 8).

usage: plot_diagnostics.py RUN_DIR [RUN_DIR ...] -o out.png [--exact-lamb-oseen] [--solver]
                           [--energy]
Each RUN_DIR holds a diagnostics.csv; the legend uses the directory name, or
summary.json's case and viscosity when present. --solver adds a second row: KSP
iterations per pressure solve (ISPH runs; WCSPH has no solve) and wall seconds per step
against t. --energy draws the kinetic energy E(t)/E(0) in place of y_v.
"""
import argparse
import csv
import json
import math
from pathlib import Path

import venv_python  # noqa: E402  (scripts/venv_python.py)

venv_python.require("matplotlib")
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(run_dir):
    with open(run_dir / "diagnostics.csv") as f:
        rows = list(csv.DictReader(f))
    data = {key: [float(r[key]) for r in rows] for key in ("time", "vmax", "y_v", "kinetic_energy", "step_seconds")}
    # Row 0 is the initial state; a step without a pressure solve has ksp_reason "-".
    if any(r["ksp_reason"] != "-" for r in rows[1:]):
        data["ksp_iterations"] = [float(r["ksp_iterations"]) for r in rows]
    return data


def label(run_dir):
    summary = run_dir / "summary.json"
    if summary.exists():
        s = json.loads(summary.read_text())
        return f"{run_dir.name} ({s['scheme']}, {s['viscosity']}, N={s['particles']})"
    return run_dir.name


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("-o", "--output", type=Path, default=Path("diagnostics.png"))
    parser.add_argument("--exact-lamb-oseen", action="store_true",
                        help="overlay the exact vmax of an isolated Lamb-Oseen vortex (q=0.5, Re=100)")
    parser.add_argument("--solver", action="store_true",
                        help="add KSP iterations per solve and seconds per step against t")
    parser.add_argument("--energy", action="store_true",
                        help="draw the kinetic energy relative to its start instead of y_v")
    args = parser.parse_args()
    if args.solver:
        fig, axes = plt.subplots(2, 2, figsize=(12, 9))
        (ax_v, ax_y), (ax_its, ax_sec) = axes
    else:
        fig, (ax_v, ax_y) = plt.subplots(1, 2, figsize=(12, 4.5))
    for run in args.runs:
        data = read(run)
        ax_v.plot(data["time"], data["vmax"], label=label(run))
        if args.energy:
            start = data["kinetic_energy"][0]
            ax_y.plot(data["time"], [e / start for e in data["kinetic_energy"]], label=label(run))
        else:
            ax_y.plot(data["time"], data["y_v"], label=label(run))
        if args.solver:
            if "ksp_iterations" in data:
                ax_its.plot(data["time"][1:], data["ksp_iterations"][1:], lw=0.8, label=label(run))
            ax_sec.plot(data["time"][1:], data["step_seconds"][1:], lw=0.5, label=label(run))
    if args.exact_lamb_oseen:
        nu = 2 * math.pi * 0.5 / 100
        end = max(max(read(r)["time"]) for r in args.runs)
        ts = [end * k / 200 for k in range(201)]
        ax_v.plot(ts, [0.5 * 0.6381726863 / math.sqrt(1 + 4 * nu * t) for t in ts], "k--", label="exact")
    ax_v.set(xlabel="t", ylabel="max |v|", title="Maximum velocity")
    if args.energy:
        ax_y.set(xlabel="t", ylabel="E / E(0)", title="Kinetic energy")
    else:
        ax_y.set(xlabel="t", ylabel="$y_V$", title="Velocity centroid, eq. (17)")
    panels = [ax_v, ax_y]
    if args.solver:
        ax_its.set(xlabel="t", ylabel="iterations", title="KSP iterations per pressure solve")
        ax_sec.set(xlabel="t", ylabel="s", title="Wall seconds per step")
        panels += [ax_its, ax_sec]
    for ax in panels:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
