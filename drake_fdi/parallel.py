"""Deprecated (removed in 0.4.0): many runs of the paper's arm from plain-data "cases".

Use Scenarios and :func:`drake_fdi.runs.simulate_scenarios` (the campaigns' executor);
``simulate_many`` and ``run_case`` convert their cases to Scenarios and warn.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from drake_fdi._deprecation import warn_renamed

__all__ = ["CASE_KEYS", "run_case", "scenario_of_case", "simulate_many"]

#: The keys a case may have (other keys, e.g. labels for the caller, are rejected
#: unless listed in ``extra``).
CASE_KEYS = ("faults", "monitor", "duration", "model_mass_error", "model_friction_error")


def scenario_of_case(case: dict, *, extra: Sequence[str] = ("labels",)):
    """The Scenario of a 0.2 case dict (``{"faults": [...], "monitor": {...},
    "duration": s, "model_mass_error": e, "model_friction_error": e}``).

    Args:
        case: the case, keys of :data:`CASE_KEYS`, each optional: ``faults`` a list of
            :func:`~drake_fdi.faults.make_fault` keyword dicts, ``monitor`` plain data of
            a :class:`~drake_fdi.config.MonitorConfig`, ``duration`` (s, default the
            Scenario's), ``model_mass_error`` and ``model_friction_error`` the
            monitor's model errors (:class:`~drake_fdi.scenario.ModelConfig`'s).
        extra: other keys the case may carry for the caller (ignored); any other key is
            a ValueError.
    """
    from drake_fdi._validation import from_plain
    from drake_fdi.config import MonitorConfig
    from drake_fdi.faults import make_fault
    from drake_fdi.scenario import ModelConfig, Scenario

    unknown = sorted(set(case) - set(CASE_KEYS) - set(extra))
    if unknown:
        raise ValueError(f"case: unknown key(s) {unknown}; expected some of {list(CASE_KEYS)}")
    scenario = Scenario(
        faults=[make_fault(**spec) for spec in case.get("faults", ())],
        monitor=from_plain(MonitorConfig, case.get("monitor", {}), who="case['monitor']"),
        model=ModelConfig(
            mass_error=case.get("model_mass_error", 0.0),
            friction_error=case.get("model_friction_error", 0.0),
        ),
    )
    if "duration" in case:
        scenario.duration = case["duration"]
    return scenario


def run_case(case: dict, *, extra: Sequence[str] = ("labels",)):
    """Deprecated: ``simulate_scenario(scenario_of_case(case))``.

    Args:
        case, extra: as for :func:`scenario_of_case`.
    """
    from drake_fdi.scenario import simulate_scenario

    warn_renamed("drake_fdi.parallel.run_case", "drake_fdi.simulate_scenario(Scenario(...))")
    return simulate_scenario(scenario_of_case(case, extra=extra))


def simulate_many(
    cases: Sequence[dict],
    *,
    processes: int = 2,
    progress: Callable[[int, int, dict], None] | None = None,
    extra: Sequence[str] = ("labels",),
) -> list:
    """Deprecated: :func:`drake_fdi.runs.simulate_scenarios` of the cases' Scenarios.

    Args:
        cases: plain-data cases (see :func:`scenario_of_case`).
        processes: worker processes; 1 runs them in this process.
        progress: called as ``progress(done, total, case)`` after each run.
        extra: keys the cases carry for the caller (not run options).
    """
    from drake_fdi.runs import simulate_scenarios

    warn_renamed("drake_fdi.parallel.simulate_many", "drake_fdi.runs.simulate_scenarios(scenarios)")
    if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
        raise ValueError(f"processes must be an integer >= 1, got {processes!r}")
    cases = list(cases)
    scenarios = [scenario_of_case(case, extra=extra) for case in cases]

    def report(done, total, index):
        if progress:
            progress(done, total, cases[index])

    return simulate_scenarios(scenarios, workers=processes, progress=report)
