#!/usr/bin/env python3
"""Checks the output of scripts/compare-preconditioners (used by scripts/test).

usage: check_pc_comparison.py DIR --ranks N --pcs NAME,NAME,... [--failing NAME,...]
                              [--norm preconditioned|unpreconditioned]
Fails unless DIR/pc-comparison.csv has the columns the script promises, one row per
expected preconditioner name in order (as the run reports it: `icc` on several ranks must
be named `bjacobi+icc`), positive iteration counts and times, a small final residual, the residual norm asked
for, a true relative residual ||b - A p|| / ||b|| near the solver's 1e-13, and
iterations that fall from unpreconditioned CG to incomplete Cholesky to BoomerAMG; unless
exactly the --failing rows report a solve that did not converge (their row kept, with the
failed solve's iterations); and unless DIR/pc-comparison.png is a PNG.
"""
import argparse
import csv
import math
import sys
from pathlib import Path

COLUMNS = ["pc", "ranks", "particles", "mean_iterations", "max_iterations", "setup_seconds",
           "solve_seconds", "step_seconds", "final_residual", "rtol", "residual_norm",
           "max_true_residual", "status"]


def fail(message):
    sys.exit(f"check_pc_comparison: {message}")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dir", type=Path)
    parser.add_argument("--ranks", type=int, required=True)
    parser.add_argument("--pcs", required=True, help="expected pc column, in order")
    parser.add_argument("--failing", default="", help="rows whose solve must not converge")
    parser.add_argument("--norm", default="preconditioned", help="expected residual_norm column")
    args = parser.parse_args()
    expected = args.pcs.split(",")
    failing = set(filter(None, args.failing.split(",")))

    with open(args.dir / "pc-comparison.csv") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            fail(f"columns missing from pc-comparison.csv: {missing}")
        rows = list(reader)
    names = [r["pc"] for r in rows]
    if names != expected:
        fail(f"pc column {names}, expected {expected}")
    for r in rows:
        if int(r["ranks"]) != args.ranks or int(r["particles"]) <= 0:
            fail(f"{r['pc']}: ranks {r['ranks']} (expected {args.ranks}), particles {r['particles']}")
        mean, most = float(r["mean_iterations"]), int(r["max_iterations"])
        if not (0 < mean <= most):
            fail(f"{r['pc']}: mean iterations {mean}, max {most}")
        if (r["status"] != "converged") != (r["pc"] in failing):
            fail(f"{r['pc']}: status {r['status']!r}")
        if r["pc"] in failing:
            if "DIVERGED" not in r["status"]:
                fail(f"{r['pc']}: status {r['status']!r} names no divergence reason")
            continue
        for key in ("setup_seconds", "solve_seconds", "step_seconds"):
            if not (float(r[key]) >= 0 and math.isfinite(float(r[key]))):
                fail(f"{r['pc']}: {key} = {r[key]}")
        if float(r["solve_seconds"]) > float(r["step_seconds"]):
            fail(f"{r['pc']}: solve {r['solve_seconds']} s exceeds the step's {r['step_seconds']} s")
        if not (0 <= float(r["final_residual"]) < 1e-6):
            fail(f"{r['pc']}: final residual {r['final_residual']}")
        if r["residual_norm"] != args.norm:
            fail(f"{r['pc']}: residual norm {r['residual_norm']!r}, expected {args.norm!r}")
        # rtol 1e-13 is near what CG attains in double precision: its recursive residual
        # meets it while the true one stays a few times above.
        if not (0 <= float(r["max_true_residual"]) < 1e-11):
            fail(f"{r['pc']}: true relative residual {r['max_true_residual']}")
    iterations = {r["pc"]: float(r["mean_iterations"]) for r in rows}  # failed ones too
    icc = "icc" if args.ranks == 1 else "bjacobi+icc"
    if {"none", icc, "hypre+boomeramg"} <= iterations.keys():
        if not iterations["none"] > iterations[icc] > iterations["hypre+boomeramg"]:
            fail(f"iterations do not fall none > {icc} > hypre+boomeramg: {iterations}")

    png = args.dir / "pc-comparison.png"
    if not png.exists() or png.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":
        fail(f"{png} is missing or not a PNG")
    print(f"ok: {args.dir}/pc-comparison.csv: " + ", ".join(f"{n} {iterations[n]:g}" for n in names))


if __name__ == "__main__":
    main()
