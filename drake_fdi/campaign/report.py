"""A campaign's report: metrics.json, metrics.md and the figures, per method."""

import json
from pathlib import Path

import numpy as np

from drake_fdi._outputs import write_atomically
from drake_fdi.campaign.records import RunRecord

__all__ = ["write_metrics"]


def write_metrics(
    records,
    out,
    *,
    deadline: float,
    wall_time: float | None = None,
    new_runs: int | None = None,
    workers: int | None = None,
) -> dict:
    """metrics.json, metrics.md and the figures of ``records`` (RunRecords) into ``out``,
    for the energy monitor, and in ``out/observer``, ``out/combined`` when every run
    carries the observer.

    Args:
        records: the campaign's runs: :class:`~drake_fdi.campaign.records.RunRecord`
            objects, or their :meth:`~drake_fdi.campaign.records.RunRecord.to_dict` dicts.
        out: the folder (str or Path) to write into; it must exist (``observer/`` and
            ``combined/`` are created in it).
        deadline: a detection counts within this time (s) after the onset
            (:func:`~drake_fdi.metrics.compute_metrics`).
        wall_time: the wall time (s) the campaign's new runs took, stored in
            ``metrics["throughput"]``; None: not stored.
        new_runs: how many runs this call's campaign ran (not those read back on
            resume), stored likewise; ``runs_per_minute`` is 60 × ``new_runs`` /
            ``wall_time`` when both are given and non-zero, else None.
        workers: the local workers that ran them, stored likewise; None (a Dask
            scheduler's, whose count varies): not stored.

    Returns:
        The metrics as written to ``out/metrics.json``, with ``"throughput"`` (and
        ``"observer"`` and ``"combined"``, their headline metrics, when every completed
        run carries the observer).
    """
    from drake_fdi.metrics import compute_metrics, metrics_markdown
    from drake_fdi.plotting import plot_confusion, plot_delays, plot_roc

    out = Path(out)
    records = [r if isinstance(r, RunRecord) else RunRecord.from_dict(r) for r in records]
    metrics = compute_metrics(records, deadline=deadline)
    ok = [r for r in records if r.ok]
    sim = [r.simulation_time for r in ok]
    given = {"wall_time": wall_time, "new_runs": new_runs, "workers": workers}
    metrics["throughput"] = {
        **{k: v for k, v in given.items() if v is not None},
        "runs_per_minute": 60.0 * new_runs / wall_time if wall_time and new_runs else None,
        "simulation_s_per_run_median": float(np.median(sim)) if sim else None,
        "overhead_s_per_run_median": float(np.median([r.wall_time - r.simulation_time for r in ok]))
        if ok
        else None,
    }
    if ok and all(r.observer_diagnosis is not None for r in ok):
        for method in ("observer", "combined"):
            other = compute_metrics(records, deadline=deadline, method=method)
            folder = out / method
            folder.mkdir(exist_ok=True)
            text = json.dumps(other, indent=1, default=float) + "\n"
            write_atomically(folder / "metrics.json", text)
            title = f"Campaign metrics: {_TITLES[method]}"
            write_atomically(folder / "metrics.md", metrics_markdown(other, title=title))
            plot_roc(other, folder / "roc.png")
            plot_delays(other, folder / "delays.png")
            plot_confusion(other, folder / "confusion.png")
            metrics[method] = {k: other[k] for k in _SUMMARY}
    write_atomically(out / "metrics.json", json.dumps(metrics, indent=1, default=float) + "\n")
    write_atomically(out / "metrics.md", metrics_markdown(metrics))
    plot_roc(metrics, out / "roc.png")
    plot_delays(metrics, out / "delays.png")
    plot_confusion(metrics, out / "confusion.png")
    return metrics


_TITLES = {
    "observer": "momentum observer",
    "combined": "first alarm of either, the simpler isolation",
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
