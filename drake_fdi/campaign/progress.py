"""A campaign's progress and its warnings on stderr.

On a terminal, one line rewritten in place (runs done / failed / elapsed / ETA); in a
log (no TTY), a line at every 5 % of the runs and at least every 30 s, so that a
campaign in a batch job shows it is alive. Warnings (a stuck run, no workers) are lines
of their own, also with ``progress=False``.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Progress of ``total`` runs of which ``skipped`` were done before.

    Args:
        total: the campaign's runs.
        skipped: runs already in the folder.
        stream: where to write (default: stderr).
        show: print the progress (warnings are printed regardless).
        every: a line at every this share of the runs left (no TTY).
        heartbeat: and at least every this many seconds (no TTY).
    """

    def __init__(
        self,
        total: int,
        skipped: int,
        *,
        stream=None,
        show: bool = True,
        every: float = 0.05,
        heartbeat: float = 30.0,
    ):
        self.total, self.skipped, self.done, self.failed = total, skipped, 0, 0
        self.stream = stream or sys.stderr
        self.show = show
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.step = max(1, int(every * max(1, total - skipped)))
        self.heartbeat = heartbeat
        self.start = self.last = time.monotonic()
        self._open_line = False

    @property
    def left(self) -> int:
        return self.total - self.skipped - self.done

    def line(self) -> str:
        elapsed = time.monotonic() - self.start
        eta = f"ETA {elapsed / self.done * self.left:.0f} s" if self.done else "ETA ?"
        return (
            f"campaign: {self.skipped + self.done}/{self.total} runs "
            f"({self.failed} failed), {elapsed:.0f} s, {eta}"
        )

    def update(self, record) -> None:
        """A run completed.

        Args:
            record: its :class:`~drake_fdi.campaign.records.RunRecord` (counted as
                failed unless ``record.ok``).
        """
        self.done += 1
        self.failed += not record.ok
        if not self.show:
            return
        if self.tty or self.done % self.step == 0 or not self.left:
            self._print(self.line(), final=not self.left)

    def tick(self) -> None:
        """Called while waiting: refreshes the line (TTY) or writes a heartbeat."""
        if not self.show or not self.left:
            return
        now = time.monotonic()
        if (
            self.tty
            and now - self.last >= 1.0
            or not self.tty
            and now - self.last >= self.heartbeat
        ):
            self._print(self.line())

    def warn(self, message: str) -> None:
        """A line of its own (a warning), on a terminal below the progress line.

        Args:
            message: the line, without its newline; written even with ``show`` False.
        """
        if self._open_line:
            self.stream.write("\n")
            self._open_line = False
        self.stream.write(message + "\n")
        self.stream.flush()

    def _print(self, line: str, *, final: bool = False) -> None:
        self.last = time.monotonic()
        if self.tty and not final:
            self.stream.write("\r" + line)
            self._open_line = True
        else:
            self.stream.write(("\r" if self._open_line else "") + line + "\n")
            self._open_line = False
        self.stream.flush()
