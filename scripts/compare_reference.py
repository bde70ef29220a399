#!/usr/bin/env python3
"""Compares dipole runs with the converged free-space reference solution
(data/reference/lamb_oseen_dipole_re100_x0_2.csv; Re = 100,
x0 = 2): errors in vmax,
the vorticity centroid (x_c, y_c) and circulation of the half plane x > 0, y_V, and the
energy budget of the first steps, at the reference's times up to each run's end.

usage: compare_reference.py RUN_DIR [RUN_DIR ...] [--reference CSV] [--times 1,7,14]
                            [--csv errors.csv] [--plot compare.png [--errors]] [--label NAME ...]

Prints one markdown table row per run: the largest relative vmax error over t, the
errors at the listed times and at the run's end, and over the steps up to the first at
or after t = 0.1 the measured kinetic-energy loss against 2ν∫enstrophy (the physical
dissipation) and the reference's loss over the same time. --plot draws vmax, y_c, x_c and
y_V against t with the reference's curves; with --errors, their errors (vmax in per cent
of the reference's, the others as run − reference). Run values are interpolated linearly to the reference times (steps of
Δt ≈ 0.01-0.05 against the reference's 0.1).
"""
import argparse
import csv
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# The project's reference solution ships in data/reference/, so that
# a clone alone runs every comparison; ISPH_REFERENCE names another file.
REFERENCE = Path(os.environ.get("ISPH_REFERENCE",
                                ROOT / "data/reference/lamb_oseen_dipole_re100_x0_2.csv"))

# Run column -> reference column.
PAIRS = {"vmax": "vmax", "x_c": "xc", "y_c": "yc", "circulation": "circ", "y_v": "yV"}


def read_csv(path):
    """The numeric columns of a CSV file, by name."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    columns = {}
    for key in rows[0] if rows else []:
        try:
            columns[key] = [float(r[key]) for r in rows]
        except ValueError:
            pass  # a text column (ksp_reason, dt_limit)
    return columns


def measured(data, column):
    """(times, values) of the rows where `column` was measured: the vorticity columns are
    nan between measurements when a run sets output.vorticity_interval."""
    rows = [(t, v) for t, v in zip(data["time"], data[column]) if not math.isnan(v)]
    return [t for t, _ in rows], [v for _, v in rows]


def integral_of_rate(data, column):
    """∫ rate dt of a per-interval rate column (dissipation, viscous_dissipation): each
    measured row's rate times the time since the previous measured row (one step's Δt
    when measured every step; the first row, t = 0, starts the integral)."""
    total, previous = 0.0, data["time"][0]
    for t, rate in zip(data["time"][1:], data[column][1:]):
        if not math.isnan(rate):
            total += rate * (t - previous)
            previous = t
    return total


def interpolate(times, values, t):
    """Linear interpolation of values(times) at t (times increasing); None outside."""
    if not times or t < times[0] - 1e-12 or t > times[-1] + 1e-9:
        return None
    lo, hi = 0, len(times) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if times[mid] <= t:
            lo = mid
        else:
            hi = mid
    if times[hi] == times[lo]:
        return values[lo]
    w = (t - times[lo]) / (times[hi] - times[lo])
    return values[lo] + w * (values[hi] - values[lo])


def compare(run_dir, reference, at_times):
    run = read_csv(run_dir / "diagnostics.csv")
    missing = [c for c in PAIRS if c not in run]
    if missing:
        raise SystemExit(f"{run_dir}: diagnostics.csv lacks {', '.join(missing)}")
    t_run, t_ref = run["time"], reference["t"]
    end = t_run[-1]
    result = {"run": run_dir.name, "end": end, "max_vmax_error": 0.0, "t_max_vmax_error": 0.0}
    series = {key: [] for key in ("t", *PAIRS)}
    columns = {column: measured(run, column) for column in PAIRS}
    for k, t in enumerate(t_ref):
        if t > end + 1e-9:
            break
        series["t"].append(t)
        for column, ref_column in PAIRS.items():
            value = interpolate(*columns[column], t)
            series[column].append((value, reference[ref_column][k]))
        value, ref = series["vmax"][-1]
        error = abs(value / ref - 1.0)
        if error > result["max_vmax_error"]:
            result["max_vmax_error"], result["t_max_vmax_error"] = error, t
    for t in [*at_times, end]:
        k = min(range(len(series["t"])), key=lambda i: abs(series["t"][i] - t))
        if abs(series["t"][k] - t) > 0.051:
            continue
        tag = "end" if t == end else f"{t:g}"
        for column in PAIRS:
            value, ref = series[column][k]
            result[f"{column}({tag})"] = value
            result[f"{column}_error({tag})"] = value / ref - 1.0 if column == "vmax" else value - ref
    # Energy budget over the first 0.1 time units.
    # The steps up to the first at or after t = 0.1.
    # (of those with the vorticity measured).
    first = next((k for k in range(1, len(t_run))
                  if t_run[k] >= 0.1 - 1e-9 and not math.isnan(run["viscous_dissipation"][k])), None)
    if first is not None:
        loss = run["kinetic_energy"][0] - run["kinetic_energy"][first]
        viscous = integral_of_rate({c: run[c][:first + 1] for c in ("time", "viscous_dissipation")},
                                   "viscous_dissipation")
        result["energy_loss_0.1"] = loss
        result["energy_budget_time"] = t_run[first]
        result["viscous_loss_0.1"] = viscous
        result["reference_loss_0.1"] = reference["energy"][0] - interpolate(t_ref, reference["energy"], t_run[first])
    return result, series


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--reference", type=Path, default=REFERENCE)
    parser.add_argument("--times", default="1,7,14")
    parser.add_argument("--csv", type=Path)
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--label", action="append", default=[])
    parser.add_argument("--errors", action="store_true", help="plot the errors against the reference")
    args = parser.parse_args()
    if args.plot:
        import venv_python  # scripts/venv_python.py

        venv_python.require("matplotlib")  # before the table is printed
    if not args.reference.exists():
        sys.exit(f"no reference solution at {args.reference} (set ISPH_REFERENCE or --reference)")
    reference = read_csv(args.reference)
    at_times = [float(t) for t in args.times.split(",") if t]
    results = []
    all_series = []
    for k, run_dir in enumerate(args.runs):
        result, series = compare(run_dir, reference, at_times)
        if k < len(args.label):
            result["run"] = args.label[k]
        results.append(result)
        all_series.append((result["run"], series))
    print("| run | t end | max vmax error (at t) | vmax err (end) | x_c - ref (end) | y_c - ref (end) "
          "| Γ₊ - ref (end) | y_V - ref (end) | ΔE(≈0.1) run / 2ν∫Z / reference |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        budget = "-"
        if "energy_loss_0.1" in r:
            budget = f"{r['energy_loss_0.1']:.4f} / {r['viscous_loss_0.1']:.4f} / {r['reference_loss_0.1']:.4f}"
        print(f"| {r['run']} | {r['end']:g} | {100 * r['max_vmax_error']:.2f}% ({r['t_max_vmax_error']:.1f}) "
              f"| {100 * r.get('vmax_error(end)', math.nan):+.2f}% | {r.get('x_c_error(end)', math.nan):+.4f} "
              f"| {r.get('y_c_error(end)', math.nan):+.4f} | {r.get('circulation_error(end)', math.nan):+.4f} "
              f"| {r.get('y_v_error(end)', math.nan):+.4f} | {budget} |")
    if args.csv:
        keys = sorted({key for r in results for key in r}, key=lambda k: (k != "run", k))
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=keys)
            writer.writeheader()
            writer.writerows(results)
        print(f"wrote {args.csv}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, 2, figsize=(11, 8))
        panels = [("vmax", "vmax"), ("y_c", "y_c"), ("x_c", "x_c"), ("y_v", "y_V (eq. 17)")]

        def error(column, value, ref):
            if value is None:
                return math.nan
            return 100 * (value / ref - 1) if column == "vmax" else value - ref

        for ax, (column, title) in zip(axes.flat, panels):
            for name, series in all_series:
                if args.errors:
                    ax.plot(series["t"], [error(column, v, ref) for v, ref in series[column]], label=name)
                else:
                    ax.plot(series["t"], [v for v, _ in series[column]], label=name)
            if args.errors:
                ax.axhline(0, color="k", lw=0.6)
                title = f"{title} error (%)" if column == "vmax" else f"{title} − reference"
            else:
                t_ref = [t for t in reference["t"] if t <= max(s["t"][-1] for _, s in all_series) + 1e-9]
                ax.plot(t_ref, reference[PAIRS[column]][: len(t_ref)], "k--", label="reference (free space)")
            ax.set_title(title)
            ax.set_xlabel("t")
        axes[0, 0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
