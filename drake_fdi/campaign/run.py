"""``run_campaign``: a campaign's runs into its folder, then its report."""

import json
import time
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from drake_fdi._outputs import write_atomically
from drake_fdi.campaign.config import CampaignConfig
from drake_fdi.campaign.executors import execute
from drake_fdi.campaign.folder import _check_same_campaign, _done
from drake_fdi.campaign.progress import Progress
from drake_fdi.campaign.report import write_metrics
from drake_fdi.campaign.worker import simulate_run

__all__ = ["run_campaign"]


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
    write_atomically(out / "campaign.yaml", text)
    base = getattr(config.base, "_base_directory", "")
    todo = sorted(set(range(config.runs)) - _done(runs_dir))
    report = Progress(config.runs, config.runs - len(todo)) if progress else None
    start = time.perf_counter()
    for record in execute(simulate_run, text, todo, base, workers=workers, scheduler=scheduler):
        write_atomically(runs_dir / f"run-{record['index']:05d}.json", json.dumps(record))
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
