"""One campaign run in a worker process: its Scenario built from plain data, simulated,
reduced to the record the metrics read."""

import time
import traceback

import numpy as np

from drake_fdi.campaign.config import loads_campaign
from drake_fdi.campaign.draws import run_spec

__all__ = ["simulate_run"]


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
