"""What a benchmark result was measured with, recorded beside it (not a benchmark).

Every script here writes ``**environment()`` into its JSON, so that a result says which
machine, Python, Drake and drake_fdi it measured.
"""

from __future__ import annotations

import os
import platform
import subprocess
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["environment"]


def _version(distribution: str) -> str | None:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return None


def _commit() -> str | None:
    """The checkout's commit (with "+" when it has changes), None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"], cwd=here, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
        )
    except OSError:
        return None
    if head.returncode:
        return None
    return head.stdout.strip() + ("+" if dirty.stdout.strip() else "")


def environment() -> dict:
    """{machine, cpus, python, drake, drake_fdi, commit, numpy, scipy, date}: the
    installed distributions' versions (``importlib.metadata``), None where absent."""
    return {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared), "
        f"Python {platform.python_version()}",
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "drake": _version("drake"),
        "drake_fdi": _version("drake_fdi"),
        "commit": _commit(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
