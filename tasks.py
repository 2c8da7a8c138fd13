"""Set up the project's virtual environment and run its main job or its test suite.

    python3 tasks.py run     # set up .venv, run the default job on the project's own map
    python3 tasks.py test    # set up .venv, lint with ruff, run the whole pytest suite

The environment is created at ``.venv`` with the interpreter that runs this script (Python 3.10 or newer) and
reinstalled only when ``pyproject.toml`` changes. Extra arguments after the command go to the job or to pytest.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PYTHON = BIN / "python"
INSTALL_INPUTS = [ROOT / "pyproject.toml"]
STAMP = VENV / ".installed"


def run(*command):
    """Run a command in the repository, echoing it; exit with its status if it fails."""
    print("+", " ".join(str(c) for c in command), flush=True)
    status = subprocess.call([str(c) for c in command], cwd=ROOT)
    if status != 0:
        sys.exit(status)


def setup():
    """Create ``.venv`` and install the project with its development extras, unless already up to date."""
    if sys.version_info < (3, 10):  # noqa: UP036 (this script may be started by an older Python)
        sys.exit(f"Python 3.10 or newer is needed; this is {sys.version.split()[0]}")
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in INSTALL_INPUTS)).hexdigest()
    if STAMP.is_file() and STAMP.read_text() == digest and PYTHON.exists():
        return
    if not PYTHON.exists():
        print(f"+ creating {VENV}", flush=True)
        venv.create(VENV, with_pip=True)
    run(PYTHON, "-m", "pip", "install", "--quiet", "--upgrade", "pip")
    run(PYTHON, "-m", "pip", "install", "--quiet", "-e", ".[dev]")
    STAMP.write_text(digest)


def main_job(extra):
    run(PYTHON, "-m", "localization.bench", "--map", "basement_loop", *extra)


def test_suite(extra):
    run(BIN / "ruff", "check", ".")
    run(BIN / "ruff", "format", "--check", ".")
    run(PYTHON, "-m", "pytest", *extra)


COMMANDS = {"run": main_job, "test": test_suite}


def main(argv):
    if not argv or argv[0] not in COMMANDS:
        sys.exit(f"usage: python3 tasks.py {{{'|'.join(COMMANDS)}}} [args...]")
    setup()
    COMMANDS[argv[0]](argv[1:])


if __name__ == "__main__":
    main(sys.argv[1:])
