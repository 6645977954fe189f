"""Monte Carlo campaigns: many randomized runs of a Scenario, on Dask, with FDI metrics.

    drake-fdi campaign --print-config > campaign.yaml     # a commented, working example
    drake-fdi campaign campaign.yaml --out DIR [--workers N] [--scheduler ADDRESS] [--runs N]

A :class:`CampaignConfig` (YAML, like a Scenario) holds a base Scenario and the
distributions of a run: the share of nominal runs, the fault kinds with their magnitude
ranges, the actuators, the onset range, the monitor's model-error ranges. Run i draws its
values from ``numpy.random.default_rng([seed, i])`` and its noise seed from the same
stream, so a campaign is reproducible run by run, on any machine and any number of
workers.

Execution: on Dask (``dask.distributed``, the optional extra ``drake_fdi[campaign]``): a
``LocalCluster`` of ``--workers`` single-threaded worker processes, or an existing
scheduler (``--scheduler tcp://host:8786``). Without Dask installed, a local process pool
does the same (said on stderr). Each worker builds its run's diagram from plain data
(Drake objects do not pickle) and returns a small record (the diagnosis, the fault, the
residual sampled at 1/64 s for the ROC); the client writes ``DIR/runs/run-NNNNN.json``
atomically (a temporary name, then a rename). Rerunning the same command after a crash or
``kill -9`` skips the runs already written and loses none; a larger ``runs`` extends a
campaign (each run's draws depend only on the seed and its index), any other change to
the config is refused for a folder that holds runs. A run that raises is recorded
as failed, with its error, and the campaign goes on. At the end, :mod:`drake_fdi.metrics`
writes ``DIR/metrics.json``, ``DIR/metrics.md`` and the figures ``roc.png``,
``delays.png`` and ``confusion.png``.
"""

import json
import os
import sys
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from drake_fdi._validation import check_range
from drake_fdi.faults import SIZE_FIELDS, make_fault
from drake_fdi.scenario import Scenario, _loads_typed, _read_yaml_text

__all__ = [
    "EXAMPLE_CONFIG",
    "CampaignConfig",
    "load_campaign",
    "run_campaign",
    "run_spec",
    "simulate_run",
]

#: Period (s) at which a run's residual and threshold are kept for the ROC.
RESIDUAL_PERIOD = 1.0 / 64.0


@dataclass
class CampaignConfig:
    """A campaign (see the module docstring).

    Args:
        base: the Scenario every run starts from (sensing, model, monitor, duration...).
        runs: number of runs.
        nominal_share: share of fault-free runs, in [0, 1] (default: all).
        faults: per fault kind (``resistance``, ``efficiency``, ``vibration``), the
            [min, max] range of its magnitude (drawn log-uniformly); needed unless every
            run is nominal.
        actuators: the actuators a fault may hit (drawn uniformly).
        onset: [min, max] of the fault's onset (s), uniform.
        vibration_frequency: the vibrations' frequency (Hz).
        mass_error, friction_error: [min, max] of the monitor's model errors per run
            (uniform), when the base scenario's monitor has no identified model.
        deadline: a detection counts within this time after the onset (s).
        seed: the campaign's seed.
    """

    base: Scenario = field(default_factory=Scenario)
    runs: int = 100
    nominal_share: float = 1.0
    # Empty by default: YAML merges a map into its default, so a default entry would
    # stay in every user's map.
    faults: dict[str, list[float]] = field(default_factory=dict)
    actuators: list[int] = field(default_factory=lambda: [0, 1])
    onset: list[float] = field(default_factory=lambda: [5.0, 15.0])
    vibration_frequency: float = 2.0
    mass_error: list[float] = field(default_factory=lambda: [0.0, 0.0])
    friction_error: list[float] = field(default_factory=lambda: [0.0, 0.0])
    deadline: float = 1.0
    seed: int = 0

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        if (
            isinstance(self.runs, bool)
            or not isinstance(self.runs, int)
            or not (1 <= self.runs <= 10**6)
        ):
            raise ValueError(f"runs must be an integer in [1, 1e6], got {self.runs!r}")
        check_range("nominal_share", self.nominal_share, 0.0, 1.0, low_open=False)
        unknown = sorted(set(self.faults) - set(SIZE_FIELDS))
        if unknown or (not self.faults and self.nominal_share < 1):
            raise ValueError(
                f"faults must map some of {sorted(SIZE_FIELDS)} to [min, max] "
                f"magnitudes, got {self.faults!r}"
            )
        for kind, span in self.faults.items():
            _span(f"faults[{kind!r}]", span, 0.0, 1e6)
        if not self.actuators or any(not isinstance(a, int) or a < 0 for a in self.actuators):
            raise ValueError(
                f"actuators must be a non-empty list of actuator indices, got {self.actuators!r}"
            )
        _span("onset", self.onset, -1e-12, 1e9)
        if self.onset[1] >= self.base.duration:
            raise ValueError(
                f"onset must end before the base scenario's duration "
                f"({self.base.duration:g} s), got {self.onset!r}"
            )
        _span("mass_error", self.mass_error, -1.0, 1.0)
        _span("friction_error", self.friction_error, -1.0, 1.0)
        check_range("deadline", self.deadline, 0.0, 1e6)
        check_range("vibration_frequency", self.vibration_frequency, 0.0, 1e4)
        self.base.validate()


def _span(name, span, low, high):
    if (
        not isinstance(span, list | tuple)
        or len(span) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in span)
        or not low < span[0] <= span[1] <= high
    ):
        raise ValueError(
            f"{name} must be [min, max] with {low:g} < min <= max <= {high:g}, got {span!r}"
        )


def load_campaign(path) -> CampaignConfig:
    """The CampaignConfig of a YAML file (ValueError naming what is wrong)."""
    path = Path(path)
    config = loads_campaign(_read_yaml_text(path, "campaign"))
    config.base._base_directory = str(path.resolve().parent)
    return config


def loads_campaign(text: str) -> CampaignConfig:
    """The CampaignConfig of a YAML text (see :func:`load_campaign`)."""
    return _loads_typed(CampaignConfig, text, "campaign")


def run_spec(config: CampaignConfig, index: int) -> Scenario:
    """The Scenario of run ``index``: the base with this run's draws (reproducible)."""
    rng = np.random.default_rng([config.seed, index])
    nominal = rng.random() < config.nominal_share
    kinds = sorted(config.faults)
    kind = str(rng.choice(kinds)) if kinds else None
    actuator = int(rng.choice(config.actuators))
    lo, hi = config.faults[kind] if kind else (1.0, 1.0)
    magnitude = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if lo < hi else float(lo)
    onset = float(rng.uniform(*config.onset))
    mass_error = float(rng.uniform(*config.mass_error))
    friction_error = float(rng.uniform(*config.friction_error))
    seed = int(rng.integers(0, 2**32))
    scenario = replace(
        config.base, seed=seed, faults=[], log_period=RESIDUAL_PERIOD, log_monitor=True
    )
    scenario._base_directory = getattr(config.base, "_base_directory", "")
    if not config.base.model.identified:
        scenario.model = replace(
            config.base.model, mass_error=mass_error, friction_error=friction_error
        )
    if not nominal and kind:
        fields = {"actuator": actuator, "start": onset, SIZE_FIELDS[kind]: magnitude}
        if kind == "vibration":
            fields["frequency"] = config.vibration_frequency
        scenario.faults = [make_fault(kind, **fields)]
    return scenario


def simulate_run(config_text: str, index: int, base_directory: str = "") -> dict:
    """Run ``index`` of a campaign (its YAML text): the record the metrics read. Never
    raises: a failure is recorded with its error."""
    start = time.perf_counter()
    record = {"index": index, "status": "ok"}
    try:
        from drake_fdi.scenario import dump_scenario, simulate_scenario

        config = loads_campaign(config_text)
        config.base._base_directory = base_directory
        scenario = run_spec(config, index)
        record["scenario"] = dump_scenario(scenario)
        result = simulate_scenario(scenario)
        fault = scenario.faults[0] if scenario.faults else None
        record.update(
            {
                "duration": scenario.duration,
                "seed": scenario.seed,
                "fault": None
                if fault is None
                else {
                    **fault.to_dict(),
                    "magnitude": fault.size,
                    "label": result.metadata["faults"][0]["label"],
                },
                "diagnosis": result.metadata["diagnosis"],
                "residual_time": result.time.tolist(),
                "residual": np.round(result["residual"][:, 0], 7).tolist(),
                "threshold": np.round(result["threshold"][:, 0], 7).tolist(),
                "simulation_time": result.metadata["wall_time"],
            }
        )
        if "observer_diagnosis" in result.metadata:
            thresholds = np.asarray(result.metadata["observer_thresholds"], dtype=float)
            # NaN where the observer paused on invalid data (a whole row)
            margin = np.max(np.abs(result["observer_residual"]) / thresholds, axis=1)
            record["observer_diagnosis"] = result.metadata["observer_diagnosis"]
            record["observer_residual"] = np.round(margin, 7).tolist()
    except Exception as e:  # noqa: BLE001 - a failed run is recorded, not raised
        record.update(
            {
                "status": "failed",
                "error": f"{type(e).__name__}: {e}",
                "traceback": traceback.format_exc(limit=5),
            }
        )
    record["wall_time"] = time.perf_counter() - start
    return record


def _write_atomically(path: Path, text: str) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def _done(runs: Path) -> set[int]:
    """The runs already written whole (a file that does not parse is redone)."""
    done = set()
    for path in runs.glob("run-*.json"):
        try:
            record = json.loads(path.read_text())
            done.add(int(record["index"]))
        except (OSError, ValueError, KeyError):
            path.unlink(missing_ok=True)
    return done


def _check_same_campaign(path: Path, config: CampaignConfig) -> None:
    """Refuses to resume into a folder whose runs belong to another campaign (only
    ``runs`` may change: more runs extend a campaign, its draws are per run)."""
    try:
        previous = loads_campaign(path.read_text())
    except (OSError, ValueError):
        previous = None
    mine = replace(config, runs=1)
    if previous is None or yaml_dump_typed(replace(previous, runs=1)) != (yaml_dump_typed(mine)):
        raise ValueError(
            f"{path.parent}: its runs/ belong to another campaign (its campaign.yaml differs "
            "in more than runs); use a new --out, or remove that folder to start over"
        )


class _Progress:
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


def run_campaign(
    config: CampaignConfig,
    out,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress=True,
    config_text: str | None = None,
) -> dict:
    """Runs every missing run of ``config`` into ``out/runs`` and writes the metrics.

    Args:
        config: the campaign.
        out: the output folder (created; runs already in it are kept).
        workers: worker processes of the local cluster (ignored with ``scheduler``).
        scheduler: the address of a running Dask scheduler, or None for a local cluster.
        progress: print runs done / failed / ETA on stderr.
        config_text: the campaign's YAML (default: dumped from ``config``).

    Returns:
        The metrics (as written to ``out/metrics.json``), with ``"throughput"``.
    """
    config.validate()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ValueError(
            "scheduler must be a Dask scheduler's address (e.g. 'tcp://host:8786'), "
            f"got {scheduler!r}"
        )
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    text = config_text if config_text is not None else yaml_dump_typed(config)
    if _done(runs_dir):
        _check_same_campaign(out / "campaign.yaml", config)
    _write_atomically(out / "campaign.yaml", text)
    base = getattr(config.base, "_base_directory", "")
    todo = sorted(set(range(config.runs)) - _done(runs_dir))
    report = _Progress(config.runs, config.runs - len(todo)) if progress else None
    start = time.perf_counter()
    for record in _execute(text, todo, base, workers=workers, scheduler=scheduler):
        _write_atomically(runs_dir / f"run-{record['index']:05d}.json", json.dumps(record))
        if report:
            report(record)
    wall = time.perf_counter() - start
    records = [json.loads((runs_dir / f"run-{i:05d}.json").read_text()) for i in range(config.runs)]
    return write_metrics(
        records,
        out,
        deadline=config.deadline,
        wall_time=wall,
        new_runs=len(todo),
        workers=workers if scheduler is None else None,
    )


def _execute(text, todo, base, *, workers, scheduler):
    """Yields the records of the runs ``todo``, as they complete."""
    if not todo:
        return
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        if scheduler is not None:
            raise ValueError("--scheduler needs Dask: pip install 'drake_fdi[campaign]'") from None
        print(
            "campaign: Dask is not installed (pip install 'drake_fdi[campaign]'); running on "
            "a local process pool",
            file=sys.stderr,
        )
        yield from _execute_pool(text, todo, base, workers=workers)
        return
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=40,
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as e:
            raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({e})") from None
    try:
        futures = client.map(simulate_run, [text] * len(todo), todo, [base] * len(todo), pure=False)
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _execute_pool(text, todo, base, *, workers):
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    from drake_fdi.parallel import _exit_with_parent

    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        futures = [pool.submit(simulate_run, text, i, base) for i in todo]
        for future in as_completed(futures):
            yield future.result()


def write_metrics(records, out, *, deadline: float, **throughput) -> dict:
    """metrics.json, metrics.md and the figures of ``records`` into ``out``."""
    from drake_fdi.metrics import compute_metrics, metrics_markdown
    from drake_fdi.plotting import plot_confusion, plot_delays, plot_roc

    out = Path(out)
    metrics = compute_metrics(records, deadline=deadline)
    ok = [r for r in records if r["status"] == "ok"]
    sim = [r["simulation_time"] for r in ok]
    metrics["throughput"] = {
        **{k: v for k, v in throughput.items() if v is not None},
        "runs_per_minute": 60.0 * throughput.get("new_runs", 0) / throughput["wall_time"]
        if throughput.get("wall_time") and throughput.get("new_runs")
        else None,
        "simulation_s_per_run_median": float(np.median(sim)) if sim else None,
        "overhead_s_per_run_median": float(
            np.median([r["wall_time"] - r["simulation_time"] for r in ok])
        )
        if ok
        else None,
    }
    if ok and all("observer_diagnosis" in r for r in ok):
        for method in ("observer", "combined"):
            other = compute_metrics(records, deadline=deadline, method=method)
            folder = out / method
            folder.mkdir(exist_ok=True)
            text = json.dumps(other, indent=1, default=float) + "\n"
            _write_atomically(folder / "metrics.json", text)
            title = f"Campaign metrics: {_TITLES[method]}"
            _write_atomically(folder / "metrics.md", metrics_markdown(other, title=title))
            plot_roc(other, folder / "roc.png")
            plot_delays(other, folder / "delays.png")
            plot_confusion(other, folder / "confusion.png")
            metrics[method] = {k: other[k] for k in _SUMMARY}
    _write_atomically(out / "metrics.json", json.dumps(metrics, indent=1, default=float) + "\n")
    _write_atomically(out / "metrics.md", metrics_markdown(metrics))
    plot_roc(metrics, out / "roc.png")
    plot_delays(metrics, out / "delays.png")
    plot_confusion(metrics, out / "confusion.png")
    return metrics


_TITLES = {
    "observer": "momentum observer",
    "combined": "first alarm of either, the observer's isolation",
}

#: The headline metrics (also of the observer, under ``metrics["observer"]``).
_SUMMARY = (
    "identification_error",
    "runs",
    "failed",
    "false_alarm_rate",
    "detection_rate",
    "delay_median",
    "delay_p95",
    "isolation_accuracy",
)


#: ``drake-fdi campaign --print-config``: the good-encoder profile of the README.
EXAMPLE_CONFIG = """\
# A drake_fdi campaign (drake-fdi campaign THIS.yaml --out DIR). Every field has a
# default; see drake_fdi.campaign.CampaignConfig and drake_fdi.scenario.Scenario.
runs: 200                 # --runs N overrides
nominal_share: 0.5        # the rest get one fault each
faults:                   # kind: [min, max] magnitude, drawn log-uniformly
  efficiency: [0.05, 0.05]
actuators: [0, 1]         # the fault's actuator, uniform
onset: [5.0, 15.0]        # the fault's onset (s), uniform
deadline: 1.0             # a detection counts within this time after the onset (s)
seed: 1
base:                     # the Scenario every run starts from
  duration: 20.0
  sensing:                # good encoders: 2^18 ticks/rev, 1e-5 rad noise, 1 kHz
    rate: 1000.0
    ticks_per_revolution: 262144
    position_noise: 1.0e-05
    torque_noise: 0.5     # N m: 0.5 % of the arm's largest control torque (~101 N m)
    controller_cutoff: 100.0
    monitor_cutoff: 10.0  # the aligned low-pass on q, velocity, torque the monitor reads
  model:                  # the monitor's model: an identified one (drake-fdi identify),
    identified: ""        # or model errors drawn per run from mass_error/friction_error
  monitor:
    floor: 0.5            # J: must cover the sensing noise floor (calibrate it)
    detector: {localization: sampled}   # decisions every 1/128 s: a third cheaper than
                          # the witness, which evaluates the residual at every step
    isolator: {horizon: 2.0}
mass_error: [-0.05, 0.05]     # the monitor's inertias: the plant's x (1 + e), uniform
friction_error: [-0.2, 0.2]   # its friction likewise
"""
