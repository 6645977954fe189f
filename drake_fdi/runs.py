"""Many Scenarios at once, on the executors campaigns use (a local process pool of
spawned workers that end with their parent, or an existing Dask scheduler): the paper's
runs, studies, anything that needs whole SimulationResults back. Monte Carlo campaigns
with resumable records and metrics are :mod:`drake_fdi.campaign`.

Drake systems do not pickle: each worker receives the scenarios' YAML (which carries the
robot's and an identified model's files) and builds its own diagram; the results
(numpy arrays) come back whole.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence

__all__ = ["simulate_scenarios"]

#: How often (s) the caller polls the executor for finished runs.
_POLL = 0.2

_GUARD_HINT = (
    "the worker processes died while starting. They are spawned and re-import the "
    "__main__ module: if you call simulate_scenarios from a script, put the call under "
    '`if __name__ == "__main__":` (or pass workers=1)'
)


def _simulate(text: str, index: int, base: str = ""):
    """Worker: scenario ``index`` of the JSON list of YAML texts ``text``."""
    from drake_fdi.scenario import loads_scenario, simulate_scenario

    return simulate_scenario(loads_scenario(json.loads(text)[index]))


def simulate_scenarios(
    scenarios: Sequence,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> list:
    """Simulates every :class:`~drake_fdi.scenario.Scenario`; returns their
    SimulationResults in order.

    Args:
        scenarios: the runs.
        workers: worker processes of a local cluster or pool; 1 runs them here, one
            after the other.
        scheduler: the address of a running Dask scheduler instead of local workers.
        progress: called as ``progress(done, total, index)`` as runs finish.

    Raises:
        ValueError: a bad scenario (before anything runs), workers or scheduler.
        SimulationError: a run that could not go on (the first one's).
    """
    from drake_fdi.campaign.executors import PoolExecutor, open_executor
    from drake_fdi.scenario import Scenario, dump_scenario, simulate_scenario

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    scenarios = list(scenarios)
    for i, scenario in enumerate(scenarios):
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenarios[{i}] must be a Scenario, got {type(scenario).__name__}")
        try:
            scenario.validate()
        except ValueError as e:
            raise ValueError(f"scenarios[{i}]: {e}") from None
    results: list = [None] * len(scenarios)
    if workers == 1 and scheduler is None:
        for i, scenario in enumerate(scenarios):
            results[i] = simulate_scenario(scenario)
            if progress:
                progress(i + 1, len(scenarios), i)
        return results
    text = json.dumps([dump_scenario(s) for s in scenarios])
    if scheduler is None:  # a few runs: a process pool (no cluster to start)
        executor = PoolExecutor(workers)
    else:
        executor = open_executor(
            workers=workers, scheduler=scheduler, connect_timeout=30.0, notify=_say
        )
    done = 0
    try:
        executor.submit(_simulate, text, list(range(len(scenarios))), "")
        while executor.pending:
            for i, result in executor.poll(_POLL):
                if isinstance(result, BaseException):
                    if type(result).__name__ == "BrokenProcessPool":
                        raise RuntimeError(f"simulate_scenarios: {_GUARD_HINT}") from result
                    raise result
                results[i] = result
                done += 1
                if progress:
                    progress(done, len(scenarios), i)
    finally:
        executor.close()
    return results


def _say(message: str) -> None:
    import sys

    print(message, file=sys.stderr, flush=True)
