"""Many independent runs of the paper's experiment, in parallel worker processes
(``drake-fdi paper``, studies). Monte Carlo campaigns with resumable results and metrics
are :mod:`drake_fdi.campaign`.

Drake systems, contexts and plants do not pickle, so a case is plain data and each
worker builds its own diagram. Results (numpy arrays) come back as SimulationResults.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool

from drake_fdi.campaign.executors import process_pool
from drake_fdi.faults import make_fault

__all__ = ["CASE_KEYS", "run_case", "simulate_many"]

#: The keys a case may have (other keys, e.g. labels for the caller, are rejected
#: unless listed in ``extra``).
CASE_KEYS = ("faults", "monitor", "duration", "model_mass_error", "model_friction_error")


def run_case(case: dict, *, extra: Sequence[str] = ("labels",)):
    """One run of the arm from plain data.

    ``case = {"faults": [{"kind": ..., "actuator": ..., ...}, ...], "monitor": {fields of
    MonitorConfig, nested dicts for "detector" and "isolator"}, "duration": s,
    "model_mass_error": e, "model_friction_error": e}``; every key is optional; keys in
    ``extra`` are carried but not used.
    """
    from drake_fdi._validation import from_plain
    from drake_fdi.experiment import simulate_arm
    from drake_fdi.monitor import MonitorConfig
    from drake_fdi.paper import PAPER_DURATION

    unknown = sorted(set(case) - set(CASE_KEYS) - set(extra))
    if unknown:
        raise ValueError(f"case: unknown key(s) {unknown}; expected some of {list(CASE_KEYS)}")
    faults = [make_fault(**spec) for spec in case.get("faults", ())]
    config = from_plain(MonitorConfig, case.get("monitor", {}), who="case['monitor']")
    return simulate_arm(
        faults,
        duration=case.get("duration", PAPER_DURATION),
        monitor_config=config,
        model_mass_error=case.get("model_mass_error", 0.0),
        model_friction_error=case.get("model_friction_error", 0.0),
    )


_GUARD_HINT = (
    "the worker processes died while starting. They are spawned and re-import the "
    "__main__ module: if you call simulate_many from a script, put the call under "
    '`if __name__ == "__main__":` (or pass processes=1)'
)


def simulate_many(
    cases: Sequence[dict],
    *,
    processes: int = 2,
    progress: Callable[[int, int, dict], None] | None = None,
    extra: Sequence[str] = ("labels",),
) -> list:
    """Runs every case (see :func:`run_case`); returns the results in the cases' order.

    Args:
        cases: plain-data cases.
        processes: worker processes (spawned); 1 runs them in this process.
        progress: called as ``progress(done, total, case)`` after each run.
        extra: keys the cases carry for the caller (not run options).
    """
    if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
        raise ValueError(f"processes must be an integer >= 1, got {processes!r}")
    cases = list(cases)
    results: list = [None] * len(cases)
    if processes == 1:
        for i, case in enumerate(cases):
            results[i] = run_case(case, extra=extra)
            if progress:
                progress(i + 1, len(cases), case)
        return results
    for case in cases:  # plain-data errors here, not in a worker
        unknown = sorted(set(case) - set(CASE_KEYS) - set(extra))
        if unknown:
            raise ValueError(f"case: unknown key(s) {unknown}; expected some of {list(CASE_KEYS)}")
    pool = process_pool(processes)
    try:
        futures = {pool.submit(run_case, case, extra=extra): i for i, case in enumerate(cases)}
        for done, future in enumerate(as_completed(futures), 1):
            i = futures[future]
            results[i] = future.result()
            if progress:
                progress(done, len(cases), cases[i])
    except BrokenProcessPool as e:
        raise RuntimeError(f"simulate_many: {_GUARD_HINT}") from e
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return results
