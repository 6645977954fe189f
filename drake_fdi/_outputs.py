"""A run's output files, published together or not at all (pure Python).

A run writes its files into a staging folder inside the output folder DIR
(``DIR/.drake-fdi-staging-<pid>-…``). Only when the run completes are they moved into
DIR, after which ``DIR/manifest.json`` (written last, atomically) lists the files of
that run. While files are being moved no manifest vouches for DIR, and files of an
earlier run that the new one does not write are removed. A run that fails or is killed
leaves DIR as it was (a killed one leaves its staging folder, removed by the next run).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

__all__ = ["MANIFEST", "OutputFolder"]

MANIFEST = "manifest.json"
_STAGING = ".drake-fdi-staging-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputFolder:
    """The output folder of one run (see the module docstring).

    Args:
        path: the folder DIR; created if missing.
        flag: how the caller names it in errors (e.g. ``"--out"``).
        inputs: the files the run reads: never removed, even if an earlier run's
            manifest lists them.

    Raises:
        ValueError: ``path`` is empty, is a file, lies under a file, or cannot be created
            or written — before the run spends any time.
    """

    def __init__(self, path, *, flag: str = "out", inputs=()):
        if str(path) == "":
            raise ValueError(f"{flag} must name a folder, got ''")
        self.path = Path(path)
        self._inputs = {Path(p).resolve() for p in inputs}
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{flag} {str(self.path)!r} exists and is not a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self.stage = Path(tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-", dir=self.path))
        except OSError as e:
            raise ValueError(
                f"{flag} {str(self.path)!r} cannot be written: {e.strerror or e}"
            ) from None

    def file(self, name: str) -> Path:
        """Where the run writes its file ``name`` (in the staging folder)."""
        return self.stage / name

    def commit(self, **record) -> list[str]:
        """Publishes the staged files into the folder; returns their names.

        ``record``: extra plain data for the manifest (e.g. the command line).
        """
        names = sorted(p.name for p in self.stage.iterdir() if p.is_file())
        manifest = self.path / MANIFEST
        previous = []
        if manifest.is_file():
            try:
                previous = json.loads(manifest.read_text()).get("files", [])
            except (OSError, ValueError):
                previous = []
        manifest.unlink(missing_ok=True)
        for name in set(previous) - set(names):
            if (self.path / name).resolve() not in self._inputs:
                (self.path / name).unlink(missing_ok=True)
        for name in names:
            os.replace(self.stage / name, self.path / name)
        entry = {"files": names, "completed": time.strftime("%Y-%m-%dT%H:%M:%S"), **record}
        staged = self.stage / MANIFEST
        staged.write_text(json.dumps(entry, indent=2) + "\n")
        os.replace(staged, manifest)
        shutil.rmtree(self.stage, ignore_errors=True)
        self._remove_stale()
        return names

    def discard(self) -> None:
        """Drops the staged files; the folder stays as it was."""
        shutil.rmtree(self.stage, ignore_errors=True)

    def _remove_stale(self) -> None:
        for stage in self.path.glob(f"{_STAGING}*"):
            try:
                pid = int(stage.name[len(_STAGING) :].split("-")[0])
            except ValueError:
                continue
            if not _alive(pid):
                shutil.rmtree(stage, ignore_errors=True)

    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is not None:
            self.discard()
