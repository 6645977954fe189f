"""One campaign run in a worker process: its Scenario built from plain data (Drake
objects do not pickle), simulated, reduced to the :class:`~drake_fdi.campaign.records.RunRecord`
the metrics read."""

import functools
import time
import traceback

import numpy as np

from drake_fdi.campaign.draws import run_spec
from drake_fdi.campaign.records import FaultRecord, RunRecord

__all__ = ["simulate_run"]


@functools.lru_cache(maxsize=4)
def _campaign(config_text: str, base_directory: str):
    """The config of a campaign's text and its identity (read once per worker)."""
    from drake_fdi.campaign.config import _parse_campaign, campaign_identity

    config = _parse_campaign(config_text, base_directory=base_directory)
    return config, campaign_identity(config)


def simulate_run(config_text: str, index: int, base_directory: str = "") -> RunRecord:
    """Run ``index`` of a campaign (its YAML text; relative paths in it from
    ``base_directory``). Never raises: a failure is recorded with its error.

    Args:
        config_text: the campaign's YAML (parsed once per worker process: the last 4
            with their ``base_directory`` are cached, with their identity).
        index: the run's index (:func:`~drake_fdi.campaign.draws.run_spec`).
        base_directory: the folder relative paths in ``config_text`` are read from;
            empty: the worker's working folder.
    """
    start = time.perf_counter()
    identity, scenario_text = "", None
    try:
        from drake_fdi.diagnosis import Diagnosis
        from drake_fdi.scenario import dump_scenario, simulate_scenario

        config, identity = _campaign(config_text, base_directory)
        scenario = run_spec(config, index)
        scenario_text = dump_scenario(scenario)
        result = simulate_scenario(scenario)
        fault = scenario.faults[0] if scenario.faults else None
        margin = observer = None
        if "observer_diagnosis" in result.metadata:
            thresholds = np.asarray(result.metadata["observer_thresholds"], dtype=float)
            if "observer_threshold" in result:  # the band, which may follow the motion
                thresholds = result["observer_threshold"]
            # NaN where the observer paused on invalid data (a whole row)
            margin = np.max(np.abs(result["observer_residual"]) / thresholds, axis=1)
            margin = tuple(np.round(margin, 7).tolist())
            observer = Diagnosis.from_dict(result.metadata["observer_diagnosis"])
        return RunRecord(
            index=index,
            status="ok",
            campaign=identity,
            duration=float(scenario.duration),
            seed=int(scenario.seed),
            fault=None
            if fault is None
            else FaultRecord(
                kind=fault.kind,
                actuator=fault.actuator,
                start=float(fault.start),
                size=fault.size,
                label=result.metadata["faults"][0]["label"],
            ),
            diagnosis=Diagnosis.from_dict(result.metadata["diagnosis"]),
            observer_diagnosis=observer,
            residual_time=tuple(result.time.tolist()),
            residual=tuple(np.round(result["residual"][:, 0], 7).tolist()),
            threshold=tuple(np.round(result["threshold"][:, 0], 7).tolist()),
            observer_margin=margin,
            simulation_time=float(result.metadata["wall_time"]),
            wall_time=time.perf_counter() - start,
            scenario=scenario_text,
        )
    except Exception as e:  # noqa: BLE001 - a failed run is recorded, not raised
        return RunRecord(
            index=index,
            status="failed",
            campaign=identity,
            error=f"{type(e).__name__}: {e}",
            traceback=traceback.format_exc(limit=5),
            wall_time=time.perf_counter() - start,
            scenario=scenario_text,
        )
