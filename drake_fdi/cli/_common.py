"""What every ``drake-fdi`` subcommand shares: one-line errors, checked numbers, output
folders, progress on stderr and the file backend of matplotlib.

Pure Python: a subcommand checks its arguments with these before it imports Drake.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

__all__ = [
    "CliError",
    "Parser",
    "Progress",
    "command_line",
    "number",
    "output_folder",
    "use_file_backend",
]


class CliError(Exception):
    """A user error: printed as one line on stderr, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are CliErrors (one line, exit status 2)."""

    def error(self, message):
        raise CliError(message)


def number(
    flag: str, text: str, *, low=None, high=None, low_open=True, high_open=True, integer=False
):
    """The value of ``flag`` (as the user typed it: ``text``), range-checked."""
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise CliError(f"{flag} must be {kind}, got {text!r}") from None
    if not math.isfinite(value):
        raise CliError(f"{flag} must be finite, got {text!r}")
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        interval = (
            ("(" if low_open or low is None else "[")
            + f"{lo}, {hi}"
            + (")" if high_open or high is None else "]")
        )
        raise CliError(f"{flag} must be in {interval}, got {text!r}")
    return value


def output_folder(path, *, inputs=(), outputs=()):
    """The run's :class:`~drake_fdi._outputs.OutputFolder`, checked before anything runs
    (one-line errors). ``inputs``: the files the command reads (never removed or
    overwritten); ``outputs``: the names of the files it writes (checked against them)."""
    from drake_fdi._outputs import OutputFolder

    try:
        return OutputFolder(path, flag="--out", inputs=inputs, outputs=outputs)
    except ValueError as e:
        raise CliError(str(e)) from None


def use_file_backend() -> None:
    """Only the command line chooses matplotlib's backend (files, no screen)."""
    import matplotlib

    matplotlib.use("Agg")


def command_line(name: str) -> str:
    """``drake-fdi NAME ARGS...`` as typed, for a manifest."""
    return f"drake-fdi {name} " + " ".join(sys.argv[2:])


class Progress:
    """A one-line progress display on stderr (a bar on a terminal, steps otherwise)."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.start = time.perf_counter()
        self._last_decile = -1

    def __call__(self, t: float, total: float):
        frac = min(max(t / total, 0.0), 1.0)
        elapsed = time.perf_counter() - self.start
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(
                f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  t={t:6.2f} s  {elapsed:5.1f} s"
            )
            if frac >= 1.0:
                self.stream.write("\n")
        else:
            decile = int(10 * frac)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(
                    f"{self.label}: {100 * frac:3.0f}% (t={t:.2f} s, {elapsed:.1f} s)\n"
                )
        self.stream.flush()
