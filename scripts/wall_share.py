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
the error its setting makes on its own. The columns are the relative vmax error (%) and
y_c - y_c,ref; the table gives the times listed and the largest |error| over t, the plot
both against t.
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


def errors(run_dir, reference):
    """{t: (vmax error in %, y_c - ref)} at the reference times up to the run's end."""
    run = read_csv(run_dir / "diagnostics.csv")
    vmax, y_c = measured(run, "vmax"), measured(run, "y_c")
    out = {}
    for t, v_ref, y_ref in zip(reference["t"], reference["vmax"], reference["yc"]):
        v, y = interpolate(*vmax, t), interpolate(*y_c, t)
        if v is None or y is None:
            break
        out[round(t, 6)] = (100 * (v / v_ref - 1), y - y_ref)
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
        share = [weight * (small[t][i] - large[t][i]) for i in range(2)]
        row = {"t": t, "vmax_err_R1": small[t][0], "vmax_err_R2": large[t][0], "vmax_wall_share_R1": share[0],
               "vmax_unbounded": small[t][0] - share[0], "y_c_err_R1": small[t][1], "y_c_err_R2": large[t][1],
               "y_c_wall_share_R1": share[1], "y_c_unbounded": small[t][1] - share[1]}
        for name, target in targets:
            if t in target:
                row[f"{name}_vmax_err"] = target[t][0]
                row[f"{name}_vmax_rest"] = target[t][0] - share[0]
                row[f"{name}_y_c_err"] = target[t][1]
                row[f"{name}_y_c_rest"] = target[t][1] - share[1]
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
    keys = [(f"vmax err (%), R = {r1:g}", "vmax_err_R1"), (f"vmax err (%), R = {r2:g}", "vmax_err_R2"),
            (f"vmax: the wall's share at R = {r1:g}", "vmax_wall_share_R1"), ("vmax: unbounded (a)", "vmax_unbounded")]
    for name, _ in targets:
        keys += [(f"vmax err (%), {name}", f"{name}_vmax_err"), (f"vmax: {name} less the wall", f"{name}_vmax_rest")]
    keys += [(f"y_c − ref, R = {r1:g}", "y_c_err_R1"), (f"y_c − ref, R = {r2:g}", "y_c_err_R2"),
             (f"y_c: the wall's share at R = {r1:g}", "y_c_wall_share_R1"), ("y_c: unbounded (a)", "y_c_unbounded")]
    for name, _ in targets:
        keys += [(f"y_c − ref, {name}", f"{name}_y_c_err"), (f"y_c: {name} less the wall", f"{name}_y_c_rest")]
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
