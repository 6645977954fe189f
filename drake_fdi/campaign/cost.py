"""What a campaign run costs, estimated before anything runs, and the limits past which a
config is refused (a typo such as ``duration: 1.0e6`` would otherwise run for days
without a word while its memory grows).

Memory: a run keeps every logged signal in Drake's VectorLogs, one sample each
``log_period`` (the campaign's :data:`~drake_fdi.campaign.draws.RESIDUAL_PERIOD`), then
copies them into its result: samples × logged values × 8 bytes ×
:data:`LOG_MEMORY_FACTOR`, plus :data:`WORKER_MEMORY` for the worker itself. Wall time:
:data:`WALL_PER_SIMULATED_SECOND` per simulated second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "LOG_MEMORY_FACTOR",
    "MAX_RUN_MEMORY",
    "MAX_RUN_WALL",
    "WALL_PER_SIMULATED_SECOND",
    "WORKER_MEMORY",
    "RunCost",
    "check_total",
    "format_bytes",
    "format_seconds",
]

#: Wall time (s) per simulated second of a campaign run, an estimate for planning: the
#: paper's arm with 1 kHz sensing, the energy monitor and the observer. Measured on one
#: core of a 2-core machine: 0.3-0.5 s (the example config, energy monitor only), 1.1 s
#: in the campaign benchmark (docs/performance.md, "Campaigns":
#: ``benchmarks/results/campaign_throughput.json["simulation_s_per_run_median"]`` for
#: runs of ``benchmarks/results/campaign_throughput.json["run_duration_s"]``); 1.0 keeps
#: the estimate on the safe side.
WALL_PER_SIMULATED_SECOND = 1.0

#: Bytes a run holds per logged byte: Drake's VectorLog doubles its capacity as it grows,
#: and the result copies it. Measured: 64 KB per simulated second of memory growth
#: against 24.6 KB logged (48 values at 64 Hz), a factor 2.6.
LOG_MEMORY_FACTOR = 3.0

#: Memory of a worker before its run (Python, pydrake and drake_fdi imported): ~170 MB.
WORKER_MEMORY = 180 * 2**20

#: A run needing more memory than this is refused (bytes).
MAX_RUN_MEMORY = 4 * 2**30

#: A run estimated to take longer than this is refused (s of wall time).
MAX_RUN_WALL = 86400.0


@dataclass(frozen=True)
class RunCost:
    """The estimated cost of one campaign run.

    Args:
        duration: simulated time (s).
        log_period: period of its logs (s).
        logged_values: values logged per sample (all signals).
    """

    duration: float
    log_period: float
    logged_values: int

    @property
    def samples(self) -> int:
        return int(math.floor(self.duration / self.log_period)) + 1

    @property
    def memory(self) -> float:
        """Bytes: the logs as held and copied, plus the worker."""
        return self.samples * self.logged_values * 8 * LOG_MEMORY_FACTOR + WORKER_MEMORY

    @property
    def wall(self) -> float:
        """Seconds of wall time."""
        return self.duration * WALL_PER_SIMULATED_SECOND

    def check(self, *, what: str = "base.duration") -> None:
        """ValueError with the estimate and how to lower it, if a run exceeds the limits
        (:data:`MAX_RUN_MEMORY`, :data:`MAX_RUN_WALL`).

        Args:
            what: the field the message names and says to lower (``"duration"`` for a
                Scenario's own check).
        """
        if self.memory <= MAX_RUN_MEMORY and self.wall <= MAX_RUN_WALL:
            return
        longest = MAX_RUN_WALL / WALL_PER_SIMULATED_SECOND
        per_second = (self.memory - WORKER_MEMORY) / self.duration
        if per_second > 0:  # no logged values: the memory does not grow with duration
            longest = min(longest, (MAX_RUN_MEMORY - WORKER_MEMORY) / per_second)
        raise ValueError(
            f"{what} {self.duration:g} s: a run would need ~{format_bytes(self.memory)} of "
            f"memory ({self.samples} log samples x {self.logged_values} values x 8 B x "
            f"{LOG_MEMORY_FACTOR:g}) and ~{format_seconds(self.wall)} of wall time "
            f"({WALL_PER_SIMULATED_SECOND:g} s per simulated second, an estimate); the "
            f"limits are {format_bytes(MAX_RUN_MEMORY)} and {format_seconds(MAX_RUN_WALL)} "
            f"per run: lower {what} to at most {longest:.3g} s"
        )


def check_total(cost: RunCost, runs: int, workers: int, max_hours: float) -> None:
    """ValueError if ``runs`` runs of ``cost`` on ``workers`` workers would take longer
    than ``max_hours`` (an estimate), saying how to lower it.

    Args:
        cost: the estimate of one run (:attr:`RunCost.wall` each).
        runs: the runs left to run; ≤ 0: nothing to check.
        workers: the workers running them side by side (fewer than 1 counts as 1); the
            estimate is ⌈runs / workers⌉ × one run's wall time.
        max_hours: the limit (h), ``--max-hours``.
    """
    if runs <= 0:
        return
    total = cost.wall * math.ceil(runs / max(1, workers))
    if total <= 3600.0 * max_hours:
        return
    plural = "worker" if workers == 1 else "workers"
    raise ValueError(
        f"{runs} runs of {cost.duration:g} s would take ~{format_seconds(total)} on "
        f"{workers} {plural} ({WALL_PER_SIMULATED_SECOND:g} s of wall per simulated second, "
        f"an estimate), beyond --max-hours {max_hours:g}: lower runs or base.duration, add "
        "workers, or raise --max-hours"
    )


def format_bytes(n: float) -> str:
    """``n`` bytes to 3 significant digits in GiB, MiB or KiB (binary units), or in whole
    bytes below 1 KiB, for messages.

    Args:
        n: a number of bytes, ≥ 0.
    """
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def format_seconds(s: float) -> str:
    """``s`` seconds to 3 significant digits in days, h, min or s (the largest unit it
    reaches), for messages.

    Args:
        s: a duration (s), ≥ 0.
    """
    if s >= 86400.0:
        days = s / 86400.0
        return "1 day" if f"{days:.3g}" == "1" else f"{days:.3g} days"
    for unit, size in (("h", 3600.0), ("min", 60.0)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"
