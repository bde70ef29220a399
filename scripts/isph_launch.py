"""How the Python scripts start isph: the same mpirun line and environment as
scripts/run (root allowed, oversubscribed, transparent huge pages for glibc's large
allocations unless GLIBC_TUNABLES is set), so benchmarks time what a run does."""
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# ISPH_BINARY runs another build (a baseline in a benchmark comparison).
ISPH = Path(os.environ.get("ISPH_BINARY", ROOT / "target/release/isph"))


def environment():
    """os.environ with what mpirun and isph need here."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    env.setdefault("GLIBC_TUNABLES", "glibc.malloc.hugetlb=1")
    return env


def command(ranks, case, out_dir=None, overrides=(), petsc=(), flags=()):
    """mpirun -n RANKS isph CASE [-o OUT_DIR] [FLAGS] [--overwrite unless resuming]
    [--set KEY=VALUE ...] [-- PETSC ...]."""
    line = ["mpirun", "--oversubscribe", "-n", str(ranks), str(ISPH), str(case)]
    if out_dir is not None:
        line += ["-o", str(out_dir)]
    line += list(flags)
    if "--resume" not in flags:
        line.append("--overwrite")  # the scripts' own directories, made again each time
    for override in overrides:
        line += ["--set", override]
    if petsc:
        line += ["--", *petsc]
    return line
