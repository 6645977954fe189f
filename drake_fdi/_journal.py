"""Files written as they come (the live monitor's record): whole lines appended with one
``os.write`` each, fsynced every second by a background thread.

A process killed (``kill -9``) leaves every line it wrote, whole: a write of a regular
file completes before a signal is delivered, and lines are only ever written whole. What
it loses is what it had not written yet — at most ``write_period`` (0.25 s) of samples. A
power loss can lose what was not yet fsynced: up to ``sync_period`` (1 s) more. Pure
Python and numpy.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ["CsvJournal", "JsonLinesJournal", "Syncer", "write_atomic"]


class Syncer:
    """fsyncs the registered files every ``period`` s, from a daemon thread (``os.fsync``
    releases the GIL: the monitor's thread does not wait for the disk)."""

    def __init__(self, period: float = 1.0):
        self.period = period
        self._fds: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="drake-fdi-fsync", daemon=True)
        self._thread.start()

    def add(self, fd: int) -> None:
        with self._lock:
            self._fds.add(fd)

    def remove(self, fd: int) -> None:
        with self._lock:
            self._fds.discard(fd)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.sync()

    def sync(self) -> None:
        with self._lock:
            fds = list(self._fds)
        for fd in fds:
            # closed meanwhile, or a filesystem without fsync: nothing to do
            with contextlib.suppress(OSError):
                os.fsync(fd)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.sync()


class _Appender:
    """An append-only file written by whole chunks."""

    def __init__(self, path: Path, syncer: Syncer | None):
        self.path = Path(path)
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        self.syncer = syncer
        if syncer is not None:
            syncer.add(self.fd)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:  # a regular file takes it at once; loop for the rare partial write
            written = os.write(self.fd, view)
            view = view[written:]

    def close(self) -> None:
        if self.fd < 0:
            return
        if self.syncer is not None:
            self.syncer.remove(self.fd)
        with contextlib.suppress(OSError):
            os.fsync(self.fd)
        os.close(self.fd)
        self.fd = -1


class CsvJournal(_Appender):
    """A CSV log as :func:`~drake_fdi.logs.load_log` reads it, appended as samples come.

    Args:
        path: the new file (an existing one is refused).
        header: the column names.
        syncer: the :class:`Syncer` that fsyncs it.
        write_period: the longest time (s) rows wait in memory before they are written.
    """

    def __init__(self, path, header, *, syncer: Syncer | None, write_period: float = 0.25):
        super().__init__(path, syncer)
        self.width = len(header)
        self.write_period = write_period
        self._pending: list[str] = []
        self._last_write = time.monotonic()
        self.rows = 0
        self.write((",".join(header) + "\n").encode())

    def append(self, rows: np.ndarray) -> None:
        """Rows (N, width) of numbers; written within ``write_period``. Each float is
        written as its shortest round-trip text (the log reads back exactly)."""
        if not len(rows):
            return
        self._pending.append(
            "".join(",".join(map(repr, row)) + "\n" for row in np.asarray(rows).tolist())
        )
        self.rows += len(rows)
        if time.monotonic() - self._last_write >= self.write_period:
            self.flush()

    def flush(self) -> None:
        if self._pending:
            self.write("".join(self._pending).encode())
            self._pending.clear()
        self._last_write = time.monotonic()

    def close(self) -> None:
        if self.fd >= 0:
            self.flush()
        super().close()


class JsonLinesJournal(_Appender):
    """One JSON object per line, each written at once."""

    def append(self, entry: dict) -> None:
        self.write((json.dumps(entry, default=_plain) + "\n").encode())


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def write_atomic(path, text: str) -> None:
    """Writes ``path`` whole or not at all (a temporary file, fsynced, renamed)."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temporary, path)
