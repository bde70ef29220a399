#!/usr/bin/env python3
"""The wall's share of a dipole run's error against the free-space reference, at every
reference time, from two runs at the same particle spacing in discs of radius R1 < R2.

usage: wall_share.py SMALL_RUN LARGE_RUN [--target RUN [--label NAME] ...] [--csv out.csv]
                     [--plot out.png] [--times 1,7,14]

The wall's image flow is of size mu/R^2 (mu the dipole moment), so each error follows
e(R, t) = a(t) + b(t)/R^2 (docs/validation.md#the-wall): from the two runs
b = (e1 - e2) / (1/R1^2 - 1/R2^2), and the wall's share at radius R is b/R^2; a is the
error of the unbounded plane at that spacing (the wall's share is taken to be the same at
the target's setting). Each --target run (another setting in a disc
of R1, its radius read from its case.toml) is split into the wall's share and the rest,
the error its setting makes on its own. The columns are the relative vmax error (%),
y_c - y_c,ref and x_c - x_c,ref (the vortex of x > 0); the table gives the times listed
and the largest |error| over t, the plot the first two against t.
"""
import argparse
import csv
import math
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_reference import REFERENCE, interpolate, measured, read_csv  # noqa: E402


def radius(run_dir):
    """The disc radius the run used (its written case.toml)."""
    with open(run_dir / "case.toml", "rb") as f:
        return float(tomllib.load(f)["domain"]["radius"])


# (name, the run's diagnostics column, the reference's column, relative error in %)
QUANTITIES = [("vmax", "vmax", "vmax", True), ("y_c", "y_c", "yc", False), ("x_c", "x_c", "xc", False)]


def errors(run_dir, reference):
    """{t: (vmax error in %, y_c - ref, x_c - ref)} at the reference times up to the run's end."""
    run = read_csv(run_dir / "diagnostics.csv")
    series = [measured(run, column) for _, column, _, _ in QUANTITIES]
    out = {}
    for k, t in enumerate(reference["t"]):
        values = [interpolate(*s, t) for s in series]
        if any(v is None for v in values):
            break
        out[round(t, 6)] = tuple(100 * (v / reference[ref][k] - 1) if relative else v - reference[ref][k]
                                 for v, (_, _, ref, relative) in zip(values, QUANTITIES))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("small", type=Path)
    parser.add_argument("large", type=Path)
    parser.add_argument("--target", type=Path, action="append", default=[])
    parser.add_argument("--label", action="append", default=[], help="a name for each --target, in order")
    parser.add_argument("--csv", type=Path)
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--times", default="1,7,14")
    parser.add_argument("--reference", type=Path, default=REFERENCE)
    args = parser.parse_args()
    if args.plot:
        import venv_python  # scripts/venv_python.py

        venv_python.require("matplotlib")
    reference = read_csv(args.reference)
    r1, r2 = radius(args.small), radius(args.large)
    if not r1 < r2:
        sys.exit(f"the first run's disc must be the smaller: R = {r1:g} and {r2:g}")
    small, large = errors(args.small, reference), errors(args.large, reference)
    targets = []
    for k, run in enumerate(args.target):
        if radius(run) != r1:
            sys.exit(f"{run}: R = {radius(run):g}, not the small run's {r1:g}")
        targets.append((args.label[k] if k < len(args.label) else run.name, errors(run, reference)))
    times = sorted(set(small) & set(large))
    if not times:
        sys.exit("the two runs share no reference time")
    weight = (1 / r1**2) / (1 / r1**2 - 1 / r2**2)  # share at R1 per (e1 - e2)
    rows = []
    for t in times:
        row = {"t": t}
        for i, (quantity, _, _, _) in enumerate(QUANTITIES):
            share = weight * (small[t][i] - large[t][i])
            row |= {f"{quantity}_err_R1": small[t][i], f"{quantity}_err_R2": large[t][i],
                    f"{quantity}_wall_share_R1": share, f"{quantity}_unbounded": small[t][i] - share}
            for name, target in targets:
                if t in target:
                    row[f"{name}_{quantity}_err"] = target[t][i]
                    row[f"{name}_{quantity}_rest"] = target[t][i] - share
        rows.append(row)

    def at(t):
        """The row at reference time t; none (so "-") past the runs' end."""
        row = min(rows, key=lambda row: abs(row["t"] - t))
        return row if abs(row["t"] - t) < 0.051 else {}

    def number(key, value):
        return f"{value:+.3f}" if "vmax" in key else f"{value:+.4f}"

    def largest(key):
        row = max((row for row in rows if key in row), key=lambda row: abs(row[key]), default=None)
        return "-" if row is None else f"{number(key, row[key])} ({row['t']:.1f})"

    listed = [float(t) for t in args.times.split(",") if t]
    print(f"wall's share at R = {r1:g} from R = {r1:g} and {r2:g} (e = a + b/R^2)")
    print("| quantity | " + " | ".join(f"t = {t:g}" for t in listed) + " | largest \\|value\\| (at t) |")
    print("|---|" + "---|" * (len(listed) + 1))
    keys = []
    for quantity, _, _, relative in QUANTITIES:
        error = f"{quantity} err (%)" if relative else f"{quantity} − ref"
        keys += [(f"{error}, R = {r1:g}", f"{quantity}_err_R1"), (f"{error}, R = {r2:g}", f"{quantity}_err_R2"),
                 (f"{quantity}: the wall's share at R = {r1:g}", f"{quantity}_wall_share_R1"),
                 (f"{quantity}: unbounded (a)", f"{quantity}_unbounded")]
        for name, _ in targets:
            keys += [(f"{error}, {name}", f"{name}_{quantity}_err"),
                     (f"{quantity}: {name} less the wall", f"{name}_{quantity}_rest")]
    for label, key in keys:
        values = [at(t).get(key, math.nan) for t in listed]
        print(f"| {label} | " + " | ".join("-" if math.isnan(v) else number(key, v) for v in values)
              + f" | {largest(key)} |")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]) + sorted({k for r in rows for k in r} - set(rows[0])))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.csv}")
    if args.plot:
        plot(args.plot, rows, (r1, args.small.name), (r2, args.large.name), [name for name, _ in targets])


def plot(path, rows, small, large, targets):
    """vmax error and y_c - ref against t: the two discs ((radius, name) each), the
    wall's share at R1, and each target with and without it."""
    r1 = small[0]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, quantity, unit in [(axes[0], "vmax", "vmax error (%)"), (axes[1], "y_c", "y_c − y_c,ref")]:
        t = [row["t"] for row in rows]
        ax.plot(t, [row[f"{quantity}_err_R1"] for row in rows], label=f"R = {r1:g} ({small[1]})")
        ax.plot(t, [row[f"{quantity}_err_R2"] for row in rows], label=f"R = {large[0]:g} ({large[1]})")
        ax.plot(t, [row[f"{quantity}_wall_share_R1"] for row in rows], "k:", label=f"the wall's share at R = {r1:g}")
        ax.plot(t, [row[f"{quantity}_unbounded"] for row in rows], "k--", label="unbounded (a)")
        for name in targets:
            kept = [row for row in rows if f"{name}_{quantity}_err" in row]
            line, = ax.plot([row["t"] for row in kept], [row[f"{name}_{quantity}_err"] for row in kept], label=name)
            ax.plot([row["t"] for row in kept], [row[f"{name}_{quantity}_rest"] for row in kept], "--",
                    color=line.get_color(), label=f"{name} less the wall")
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_xlabel("t")
        ax.set_ylabel(unit)
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8)
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
