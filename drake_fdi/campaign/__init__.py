"""Monte Carlo campaigns: many randomized runs of a Scenario, on Dask, with FDI metrics.

    drake-fdi campaign --print-config > campaign.yaml     # a commented, working example
    drake-fdi campaign campaign.yaml --out DIR [--workers N] [--scheduler ADDRESS] [--runs N]

A :class:`CampaignConfig` (YAML, like a Scenario) holds a base Scenario and the
distributions of a run: the share of nominal runs, the fault kinds with their size
ranges, the actuators, the onset range, the monitor's model-error ranges. Run i draws its
values from ``numpy.random.default_rng([seed, i])`` and its noise seed from the same
stream, so a campaign is reproducible run by run, on any machine and any number of
workers. A config either runs or is refused before anything runs (every field a run
checks, the model file, every run's draws, the estimated memory and wall time).

Commissioning (``commissioning:``, :class:`CommissioningConfig`): before the runs, the
monitor's model is identified from a nominal run of the base (from a prior with mass and
friction errors) and its energy floor and observer thresholds are calibrated on a second
one, from the signals the robot would log; saved in ``DIR/commissioning/``, read back on
resume, and carried to every run inside its config.

Execution: on Dask (``dask.distributed``, the optional extra ``drake_fdi[campaign]``): a
``LocalCluster`` of ``--workers`` single-threaded worker processes, or an existing
scheduler (``--scheduler tcp://host:8786``, reached within ``--connect-timeout``).
Without Dask installed, a local process pool does the same (said on stderr). Each worker
builds its run's diagram from plain data (Drake objects do not pickle) and returns a
:class:`RunRecord` (the diagnoses, the fault, the residual sampled at 1/64 s for the
ROC); the client writes ``DIR/runs/run-NNNNN.json`` atomically. One campaign writes into
DIR at a time (``DIR/campaign.lock``), and every record carries its campaign's identity:
rerunning the same command after a crash or ``kill -9`` skips the runs already written
and retries the failed ones; a larger ``runs`` extends a campaign; a folder holding
another campaign's runs is refused. At the end, :mod:`drake_fdi.metrics` writes
``DIR/metrics.json``, ``DIR/metrics.md`` and the figures ``roc.png``, ``delays.png`` and
``confusion.png``.

Modules: :mod:`~drake_fdi.campaign.config` (the config, its checks, the example),
:mod:`~drake_fdi.campaign.draws` (run i's Scenario), :mod:`~drake_fdi.campaign.worker`
(one run), :mod:`~drake_fdi.campaign.records` (:class:`RunRecord` and its JSON),
:mod:`~drake_fdi.campaign.commission` (the monitor's model and thresholds from nominal
runs, once before the runs), :mod:`~drake_fdi.campaign.folder` (lock, identity, records, resume),
:mod:`~drake_fdi.campaign.executors` (Dask, the process pool, bounded connections),
:mod:`~drake_fdi.campaign.progress`, :mod:`~drake_fdi.campaign.cost` (the estimates and
limits), :mod:`~drake_fdi.campaign.report` (the metrics files) and
:mod:`~drake_fdi.campaign.run` (:func:`run_campaign`, the pipeline).
"""

from typing import TYPE_CHECKING

from drake_fdi._lazy import lazy_exports

#: Public name -> the module of this package that defines it (imported when first used,
#: so that ``drake_fdi.campaign.executors`` and ``--print-config`` stay light).
_EXPORTS = {
    "EXAMPLE_CONFIG": "config",
    "CampaignConfig": "config",
    "CommissioningConfig": "config",
    "NominalRun": "config",
    "load_campaign": "config",
    "loads_campaign": "config",
    "RESIDUAL_PERIOD": "draws",
    "FaultRecord": "records",
    "RunRecord": "records",
    "run_spec": "draws",
    "simulate_run": "worker",
    "run_campaign": "run",
    "write_metrics": "report",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports("drake_fdi.campaign", _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs; at run time the imports are lazy
    from drake_fdi.campaign.config import (
        EXAMPLE_CONFIG,
        CampaignConfig,
        CommissioningConfig,
        NominalRun,
        load_campaign,
        loads_campaign,
    )
    from drake_fdi.campaign.draws import RESIDUAL_PERIOD, run_spec
    from drake_fdi.campaign.records import FaultRecord, RunRecord
    from drake_fdi.campaign.report import write_metrics
    from drake_fdi.campaign.run import run_campaign
    from drake_fdi.campaign.worker import simulate_run
