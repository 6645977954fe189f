"""Many independent runs of the paper's experiment, in parallel worker processes.

Drake systems, contexts and plants do not pickle, so a case is plain data — fault specs
as for :func:`~drake_fdi.faults.make_fault` and MonitorConfig fields — and each worker
builds its own diagram. Results (numpy arrays) come back as SimulationResults.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context

from drake_fdi.faults import make_fault


def run_case(case: dict):
    """One run: ``case = {"faults": [spec, ...], "monitor": {...}, "duration": s}``."""
    from drake_fdi.scenario import MonitorConfig, simulate_arm

    faults = [make_fault(**spec) for spec in case.get("faults", ())]
    config = MonitorConfig(**case.get("monitor", {}))
    return simulate_arm(faults, duration=case.get("duration", 20.0), monitor_config=config)


def simulate_many(cases: Sequence[dict], *, processes: int = 2,
                  progress: Callable[[int, int, dict], None] | None = None) -> list:  # fmt: skip
    """Runs every case (see :func:`run_case`); returns the results in the cases' order.

    Args:
        cases: plain-data cases.
        processes: worker processes (spawned); 1 runs them in this process.
        progress: called as ``progress(done, total, case)`` after each run.
    """
    if processes < 1:
        raise ValueError(f"processes must be >= 1, got {processes}")
    cases = list(cases)
    results: list = [None] * len(cases)
    if processes == 1:
        for i, case in enumerate(cases):
            results[i] = run_case(case)
            if progress:
                progress(i + 1, len(cases), case)
        return results
    with ProcessPoolExecutor(max_workers=processes, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(run_case, case): i for i, case in enumerate(cases)}
        for done, future in enumerate(as_completed(futures), 1):
            i = futures[future]
            results[i] = future.result()
            if progress:
                progress(done, len(cases), cases[i])
    return results
