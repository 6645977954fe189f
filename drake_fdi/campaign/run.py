"""``run_campaign``: a campaign's runs into its folder, then its report.

The pipeline, each step a function below:

1. **check**: the config whole (:func:`~drake_fdi.campaign.config.check_campaign`), the
   options, before anything is written;
2. **lock** the folder and **plan**: read what it holds (this campaign's records, failed
   runs to retry, records to reject) and what is left to run;
3. **commission** (:func:`~drake_fdi.campaign.commission.commission`): once before the
   runs, when the config says how: the monitor's model identified from a nominal run,
   its thresholds calibrated on another, saved in ``DIR/commissioning/`` (read back on
   resume) and folded into the config the runs get;
4. **execute** the runs left, on Dask or a process pool, writing each record as it
   completes, watching for a scheduler without workers and for runs far slower than the
   others;
5. **report**: the metrics of all the campaign's runs.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, replace
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from drake_fdi.campaign.commission import (
    COMMISSIONING,
    DIGESTED,
    commission,
    commissioning_digests,
)
from drake_fdi.campaign.config import (
    CampaignConfig,
    _parse_campaign,
    campaign_identity,
    check_campaign,
)
from drake_fdi.campaign.cost import check_total
from drake_fdi.campaign.executors import open_executor
from drake_fdi.campaign.folder import CampaignFolder, record_name
from drake_fdi.campaign.progress import Progress
from drake_fdi.campaign.records import RunRecord
from drake_fdi.campaign.report import write_metrics
from drake_fdi.campaign.worker import simulate_run

__all__ = ["SLOW_FACTOR", "NO_WORKERS_NOTICE", "run_campaign"]

#: A run taking this many times the median run so far is reported.
SLOW_FACTOR = 10.0

#: A run is reported as slow only past this many seconds (short runs vary).
SLOW_MINIMUM = 30.0

#: A scheduler without workers for this long is said on stderr (s).
NO_WORKERS_NOTICE = 30.0

#: How often the executor is polled while runs are in flight (s).
POLL = 0.5

#: The longest connect_timeout (s): an hour is a plausible wait for a scheduler that is
#: starting; beyond, a typo (1e9 s is 31 years).
MAX_CONNECT_TIMEOUT = 3600.0


def run_campaign(
    config: CampaignConfig,
    out,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress=True,
    config_text: str | None = None,
    retry_failed: bool = True,
    connect_timeout: float = 30.0,
    no_workers_timeout: float | None = None,
    max_hours: float = 24.0,
    dashboard: str | None = None,
) -> dict:
    """Runs every missing run of ``config`` into ``out/runs`` and writes the metrics.

    Args:
        config: the campaign.
        out: the output folder (created; this campaign's runs already in it are kept).
        workers: worker processes of the local cluster (ignored with ``scheduler``).
        scheduler: the address of a running Dask scheduler, or None for a local cluster.
        progress: print runs done / failed / ETA on stderr (warnings are printed anyway).
        config_text: the campaign's YAML as given (default: dumped from ``config``); it
            must be ``config``'s.
        retry_failed: run again the runs that failed before (False: keep their records).
        connect_timeout: bound (s) on connecting to ``scheduler``.
        no_workers_timeout: fail when the scheduler has had no workers for this long (s);
            None: say so on stderr after :data:`NO_WORKERS_NOTICE` s and keep waiting.
        max_hours: refuse a campaign whose runs left are estimated to take longer (on
            ``workers`` workers, or the scheduler's) than this many hours.
        dashboard: the address the local cluster serves Dask's dashboard at (e.g.
            ``":8787"``); None: no dashboard (no port taken, no warning when another
            job holds it).

    Returns:
        The metrics (as written to ``out/metrics.json``), with ``"throughput"``.

    Raises:
        ValueError: a bad config or option, a folder that another campaign holds or
            writes, a scheduler that cannot be reached, a full disk (one line each).
    """
    _check_options(workers, scheduler, connect_timeout, no_workers_timeout, max_hours)
    if dashboard is not None and (not isinstance(dashboard, str) or not dashboard.strip()):
        raise ValueError(f"dashboard must be an address such as ':8787', got {dashboard!r}")
    cost = check_campaign(config)
    # The workers get the config as loaded: its paths resolved and the files they name
    # (the robot's model, an identified model) inside it, so it runs anywhere.
    base = ""
    text = yaml_dump_typed(config)
    shown = config_text if config_text is not None else text  # campaign.yaml, for people
    identity = campaign_identity(config)
    if config_text is not None:
        given = _parse_campaign(config_text, source="config_text")
        if campaign_identity(given) != identity:
            raise ValueError("config_text must be the YAML of config, but it differs from it")
    report = Progress(config.runs, 0, show=bool(progress))
    with CampaignFolder(out, identity, notify=report.warn) as folder:
        plan = _plan(folder, config, shown, base, retry_failed=retry_failed)
        report = Progress(config.runs, config.runs - len(plan.todo), show=bool(progress))
        folder.notify = report.warn
        for line in plan.notes:
            report.warn(line)
        runs_config = commission(config, folder, say=report.warn)
        digests = None
        if runs_config is not config:  # the commissioned model and thresholds
            digests = commissioning_digests(folder.path / COMMISSIONING)
            _check_commissioned(folder, config.runs, digests)
            check_campaign(runs_config)
            text = yaml_dump_typed(runs_config)
        # a worker names the campaign of the text it got; its records carry this one's
        worker_identity = campaign_identity(_parse_campaign(text))
        start = time.perf_counter()
        if plan.todo:
            executor = open_executor(
                workers=workers,
                scheduler=scheduler,
                connect_timeout=connect_timeout,
                notify=report.warn,
                dashboard=dashboard,
            )
            try:
                count = workers if scheduler is None else executor.workers()
                if count:  # a scheduler without workers yet: no estimate
                    check_total(cost, len(plan.todo), count, max_hours)
                _execute(
                    executor,
                    folder,
                    text,
                    plan.todo,
                    base,
                    identity=identity,
                    worker_identity=worker_identity,
                    report=report,
                    expected=cost.wall,
                    scheduler=scheduler,
                    no_workers_timeout=no_workers_timeout,
                    digests=digests,
                )
            finally:
                executor.close()
        wall = time.perf_counter() - start
        records = [folder.read(i) for i in range(config.runs)]
        try:
            return write_metrics(
                records,
                out,
                deadline=config.deadline,
                wall_time=wall,
                new_runs=len(plan.todo),
                workers=workers if scheduler is None else None,
            )
        except OSError as e:
            name = Path(e.filename).name if e.filename else "the metrics"
            raise ValueError(
                f"--out {str(Path(out))!r}: cannot write {name}: {e.strerror or e} (the runs "
                "are kept: rerun the same command to write the metrics)"
            ) from None


def _check_options(workers, scheduler, connect_timeout, no_workers_timeout, max_hours) -> None:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ValueError(
            "scheduler must be a Dask scheduler's address (e.g. 'tcp://host:8786'), "
            f"got {scheduler!r}"
        )
    for name, value, optional in (
        ("connect_timeout", connect_timeout, False),
        ("no_workers_timeout", no_workers_timeout, True),
        ("max_hours", max_hours, False),
    ):
        if value is None and optional:
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or value <= 0
        ):
            raise ValueError(f"{name} must be a number > 0, got {value!r}")
    if connect_timeout > MAX_CONNECT_TIMEOUT:
        raise ValueError(
            f"connect_timeout must be in (0, {MAX_CONNECT_TIMEOUT:g}] s, got {connect_timeout!r} "
            "(an hour is a plausible wait for a scheduler that is starting)"
        )


@dataclass
class _Plan:
    """The runs left to run, and what to say about the folder."""

    todo: list
    notes: list


def _plan(folder: CampaignFolder, config, text, base, *, retry_failed: bool) -> _Plan:
    """Reads the folder (holding its lock), writes campaign.yaml, and plans the runs."""

    def legacy_matches() -> bool:
        path = folder.path / "campaign.yaml"
        try:
            previous = _parse_campaign(
                path.read_bytes().decode("utf-8"), base_directory=base, source=str(path)
            )
        except (OSError, ValueError) as e:
            reason = getattr(e, "strerror", None) or e
            raise ValueError(
                f"--out {str(folder.path)!r}: its runs/ hold records of drake_fdi 0.2.0 and "
                f"its campaign.yaml cannot be read ({reason}): cannot tell which campaign "
                "they belong to; use a new --out, or remove that folder to start over"
            ) from None
        return campaign_identity(previous) == folder.identity

    scan = folder.scan(legacy_matches=legacy_matches)
    folder.write_text("campaign.yaml", text)
    notes = []
    failed = sorted(i for i in scan.failed if i < config.runs)
    if failed and retry_failed:
        notes.append(
            f"campaign: retrying {len(failed)} failed run(s) ({_listing(failed)}); "
            "--no-retry keeps them"
        )
    done = {i for i in scan.ok if i < config.runs}
    if not retry_failed:
        done |= set(failed)
    return _Plan(todo=sorted(set(range(config.runs)) - done), notes=notes)


def _check_commissioned(folder: CampaignFolder, runs: int, digests: dict) -> None:
    """ValueError naming the first ``commissioning/`` file that differs from the one the
    folder's completed runs were made with (their records carry its digest)."""
    used: dict = {}
    for index in range(runs):
        if not (folder.runs / record_name(index)).is_file():
            continue
        record = folder.read(index)
        if record.ok and record.commissioning is not None:
            for name in sorted(set(record.commissioning) | set(digests)):
                if record.commissioning.get(name) != digests.get(name):
                    used.setdefault(name, []).append(index)
    if used:
        name = next(n for n in DIGESTED if n in used)
        runs_ = used[name]
        what = "is not there" if name not in digests else "differs"
        raise ValueError(
            f"--out {str(folder.path)!r}: {COMMISSIONING}/{name} {what} from the one run(s) "
            f"{_listing(runs_)} were made with (their records carry its digest): restore it, "
            f"or remove {COMMISSIONING}/ and runs/ to start over"
        )


def _listing(indices, limit: int = 8) -> str:
    shown = ", ".join(str(i) for i in indices[:limit])
    return shown + (f" and {len(indices) - limit} more" if len(indices) > limit else "")


def _execute(
    executor,
    folder: CampaignFolder,
    text: str,
    todo,
    base: str,
    *,
    identity: str,
    worker_identity: str,
    report: Progress,
    expected: float,
    scheduler: str | None,
    no_workers_timeout: float | None,
    digests: dict | None = None,
) -> None:
    """Runs ``todo``, writing each record as it completes (carrying ``digests``, those
    of the commissioning its monitor used), until all are written."""
    watch = _Watch(expected=expected, notify=report.warn)
    executor.submit(simulate_run, text, todo, base)
    idle_since = None
    noticed = False
    while executor.pending:
        for index, result in executor.poll(POLL):
            record = _as_record(index, result, identity, worker_identity)
            if digests is not None and record.ok:
                record = replace(record, commissioning=digests)
            folder.write(record)
            watch.completed(record)
            report.update(record)
        report.tick()
        watch.check(executor.in_flight())
        count = executor.workers()
        if count == 0:
            now = time.monotonic()
            idle_since = idle_since or now
            where = executor.name
            if not noticed and now - idle_since >= NO_WORKERS_NOTICE:
                noticed = True
                report.warn(
                    f"campaign: {where} has had no workers for {NO_WORKERS_NOTICE:g} s; "
                    + (
                        f"waiting for some (dask worker {scheduler})"
                        if scheduler
                        else "waiting for them to start"
                    )
                    + (
                        f", for at most {no_workers_timeout:g} s (--no-workers-timeout)"
                        if no_workers_timeout
                        else ""
                    )
                )
            if no_workers_timeout and now - idle_since >= no_workers_timeout:
                raise ValueError(
                    f"--scheduler {scheduler}: no workers for {no_workers_timeout:g} s "
                    f"(--no-workers-timeout); {report.skipped + report.done} of "
                    f"{report.total} runs done (rerun to resume)"
                )
        elif count:
            if noticed:
                report.warn(f"campaign: {count} worker(s) joined; running")
            idle_since, noticed = None, False


def _as_record(index: int, result, identity: str, worker_identity: str = "") -> RunRecord:
    """The record of a run, also of one whose worker died, or from a worker that runs
    another campaign (another drake_fdi, or another model file). A worker names the
    campaign of the config it got (``worker_identity``: the commissioned one); the record
    carries the campaign's ``identity``."""
    worker_identity = worker_identity or identity
    if isinstance(result, RunRecord) and result.index == index:
        if result.campaign == worker_identity:
            return replace(result, campaign=identity)
        if result.campaign == "" and not result.ok:  # failed before reading the config
            return replace(result, campaign=identity)
    if isinstance(result, RunRecord):
        return _failed(
            index,
            identity,
            f"ValueError: the worker returned run {result.index} of campaign "
            f"{result.campaign!r}, not run {index} of {identity!r} (another drake_fdi, or "
            "another model file, on that worker?)",
        )
    if isinstance(result, BaseException):
        error = f"{type(result).__name__}: {result}"
        return _failed(index, identity, f"the worker running it failed: {error}")
    return _failed(index, identity, f"TypeError: the worker returned {type(result).__name__}")


def _failed(index: int, identity: str, error: str | None) -> RunRecord:
    return RunRecord(
        index=index, status="failed", campaign=identity, error=error or "unknown error"
    )


class _Watch:
    """Reports runs far slower than the others: on completion, and while in flight."""

    def __init__(self, *, expected: float, notify):
        self.expected, self.notify = expected, notify
        self.walls: list[float] = []
        self.reported: set = set()

    def typical(self) -> tuple[float, str]:
        if len(self.walls) >= 3:
            return statistics.median(self.walls), "the median run so far"
        return self.expected, "the estimate"

    @staticmethod
    def _times(seconds: float, typical: float, what: str) -> str:
        """ "12x the median run so far (3.1 s)", or "(the estimate: 0 s)" when there is
        no positive typical time to divide by."""
        if typical > 0:
            return f"{seconds / typical:.0f}x {what} ({typical:.3g} s)"
        return f"against {what} of {typical:.3g} s"

    def completed(self, record: RunRecord) -> None:
        if len(self.walls) >= 3 and record.index not in self.reported:
            typical, what = self.typical()
            if record.wall_time > max(SLOW_FACTOR * typical, SLOW_MINIMUM):
                self.notify(
                    f"campaign: run {record.index} took {record.wall_time:.0f} s, "
                    + self._times(record.wall_time, typical, what)
                )
        if record.ok:  # a failed run's record has no wall time (0): not a typical run
            self.walls.append(record.wall_time)

    def check(self, in_flight: dict) -> None:
        typical, what = self.typical()
        limit = max(SLOW_FACTOR * typical, SLOW_MINIMUM)
        now = time.monotonic()
        for index, since in sorted(in_flight.items()):
            if index not in self.reported and now - since > limit:
                self.reported.add(index)
                self.notify(
                    f"campaign: run {index} has been running for {now - since:.0f} s, "
                    + self._times(now - since, typical, what)
                    + ": its worker may be stuck or overloaded (the campaign keeps waiting "
                    "for it)"
                )
