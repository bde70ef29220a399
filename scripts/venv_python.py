"""Runs the calling script under the project's Python venv (`.venv`, made by
scripts/setup) when a module it needs is missing from the Python running it, so that
`scripts/NAME` works as `.venv/bin/python scripts/NAME` does."""
import importlib.util
import os
import sys
from pathlib import Path

VENV = Path(__file__).resolve().parent.parent / ".venv"


def require(*modules):
    """Returns if every module can be imported; else re-executes the script under
    .venv/bin/python, or exits with what to do when that is not possible."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if not missing:
        return
    # The venv's python is a symlink to the system one: compare prefixes, not executables.
    in_venv = Path(sys.prefix).resolve() == VENV.resolve()
    python = VENV / "bin/python"
    if python.exists() and not in_venv:
        os.execv(str(python), [str(python), *sys.argv])
    sys.exit(f"{Path(sys.argv[0]).name} needs the Python modules {', '.join(missing)}: "
             f"run scripts/setup (it makes {VENV} with them)")
