"""A campaign's progress on stderr."""

import sys
import time

__all__ = ["Progress"]


class Progress:
    """runs done / failed / ETA on one line of stderr."""

    def __init__(self, total: int, skipped: int, stream=None):
        self.total, self.skipped, self.done, self.failed = total, skipped, 0, 0
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()

    def __call__(self, record) -> None:
        self.done += 1
        self.failed += record["status"] != "ok"
        elapsed = time.perf_counter() - self.start
        left = self.total - self.skipped - self.done
        eta = elapsed / self.done * left
        line = (
            f"campaign: {self.skipped + self.done}/{self.total} runs "
            f"({self.failed} failed), {elapsed:.0f} s, ETA {eta:.0f} s"
        )
        end = "\r" if self.stream.isatty() and left else "\n"
        if (
            self.stream.isatty()
            or self.done % max(1, (self.total - self.skipped) // 20) == 0
            or not left
        ):
            self.stream.write(line + end)
            self.stream.flush()
