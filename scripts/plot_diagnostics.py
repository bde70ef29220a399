#!/usr/bin/env python3
"""Plots vmax(t) and y_v(t) (eq. 17) of one or several runs to a PNG (the paper's Figs. 6, 8).

usage: plot_diagnostics.py RUN_DIR [RUN_DIR ...] -o out.png [--exact-lamb-oseen]
Each RUN_DIR holds a diagnostics.csv; the legend uses the directory name, or
summary.json's case and viscosity when present.
"""
import argparse
import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(run_dir):
    with open(run_dir / "diagnostics.csv") as f:
        rows = list(csv.DictReader(f))
    return {key: [float(r[key]) for r in rows] for key in ("time", "vmax", "y_v")}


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
    args = parser.parse_args()
    fig, (ax_v, ax_y) = plt.subplots(1, 2, figsize=(12, 4.5))
    for run in args.runs:
        data = read(run)
        ax_v.plot(data["time"], data["vmax"], label=label(run))
        ax_y.plot(data["time"], data["y_v"], label=label(run))
    if args.exact_lamb_oseen:
        nu = 2 * math.pi * 0.5 / 100
        end = max(max(read(r)["time"]) for r in args.runs)
        ts = [end * k / 200 for k in range(201)]
        ax_v.plot(ts, [0.5 * 0.6381726863 / math.sqrt(1 + 4 * nu * t) for t in ts], "k--", label="exact")
    ax_v.set(xlabel="t", ylabel="max |v|", title="Maximum velocity")
    ax_y.set(xlabel="t", ylabel="$y_V$", title="Velocity centroid, eq. (17)")
    for ax in (ax_v, ax_y):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
