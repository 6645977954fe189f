"""Files written as they come (the live monitor's record): whole lines appended with one
``os.write`` each, fsynced every second by a background thread. A write the file system
does not take whole (a full disk) is truncated back to the last whole line and raises.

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
    """An append-only file written by chunks of whole lines: of a chunk the file system
    does not take whole (a full disk, a file size limit), the whole lines it took stay
    and the torn one is cut off again (the file always ends with a whole line), and the
    OSError is raised."""

    def __init__(self, path: Path, syncer: Syncer | None):
        self.path = Path(path)
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        self.size = 0  # the bytes of whole chunks written
        self.syncer = syncer
        if syncer is not None:
            syncer.add(self.fd)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        taken = 0
        try:
            while view:  # a regular file takes it at once; loop for a partial write
                written = os.write(self.fd, view)
                view = view[written:]
                taken += written
        except OSError:
            # a full disk takes part of a chunk, then refuses the rest: keep the whole
            # lines it took, cut the torn one off
            whole = bytes(data[:taken]).rfind(b"\n") + 1
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.size + whole)
                self.size += whole
            raise
        self.size += len(data)

    def close(self) -> None:
        if self.fd < 0:
            return
        if self.syncer is not None:
            self.syncer.remove(self.fd)
        with contextlib.suppress(OSError):
            os.fsync(self.fd)
        with contextlib.suppress(OSError):  # a file system that reports errors at close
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
        try:
            self.write((",".join(header) + "\n").encode())
        except OSError:  # not even the header: no file rather than an empty one
            self.close()
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            raise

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
        """Writes the rows waiting (whole lines, or none of them: an OSError)."""
        pending, self._pending = self._pending, []
        self._last_write = time.monotonic()
        if pending:
            self.write("".join(pending).encode())

    def close(self) -> None:
        try:
            if self.fd >= 0:
                self.flush()
        finally:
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
    """Writes ``path`` whole or not at all (a temporary file, fsynced, renamed; removed
    again when the write fails): :func:`drake_fdi._outputs.write_atomically`."""
    from drake_fdi._outputs import write_atomically

    write_atomically(path, text)
