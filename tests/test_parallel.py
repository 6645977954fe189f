"""Deprecated case dicts (drake_fdi.parallel) and their replacement, runs.simulate_scenarios."""

import numpy as np
import pytest

from drake_fdi import MonitorConfig, Scenario
from drake_fdi._deprecation import DrakeFdiDeprecationWarning
from drake_fdi.faults import LossOfEfficiency
from drake_fdi.parallel import simulate_many
from drake_fdi.runs import simulate_scenarios


@pytest.mark.sim
def test_simulate_scenarios_in_process_keeps_order_and_options():
    scenarios = [
        Scenario(duration=2.0, faults=[LossOfEfficiency(1, 0.2, 1.0)]),
        Scenario(duration=1.5, monitor=MonitorConfig(floor=0.5)),
    ]
    seen = []
    first, second = simulate_scenarios(
        scenarios, workers=1, progress=lambda done, total, i: seen.append((done, i))
    )
    assert seen == [(1, 0), (2, 1)]
    assert first.time[-1] == pytest.approx(2.0) and second.time[-1] == pytest.approx(1.5)
    assert np.all(second["threshold"] == 0.5)
    assert np.abs(first["fault_actuation"][:, 1]).max() > 0


def test_simulate_scenarios_checks_its_arguments():
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match=f"workers must be an integer >= 1, got {bad}"):
            simulate_scenarios([], workers=bad)
    with pytest.raises(ValueError, match=r"scenarios\[0\] must be a Scenario, got dict"):
        simulate_scenarios([{"duration": 1.0}], workers=1)
    with pytest.raises(ValueError, match=r"scenarios\[1\]: duration must be in"):
        simulate_scenarios([Scenario(), Scenario(duration=-1.0)], workers=1)


@pytest.mark.sim
def test_case_dicts_still_run_with_a_warning_naming_the_new_call():
    cases = [
        {"faults": [dict(kind="efficiency", actuator=1, fraction=0.2, start=1.0)], "duration": 2.0}
    ]
    with pytest.warns(DrakeFdiDeprecationWarning, match=r"use drake_fdi.runs.simulate_scenarios"):
        (result,) = simulate_many(cases, processes=1)
    assert result.diagnosis.isolated_faults == pytest.approx({"J2-f2": 0.2}, rel=1e-3)


def test_unknown_case_keys_are_named():
    with pytest.warns(DrakeFdiDeprecationWarning):
        with pytest.raises(ValueError, match=r"case: unknown key\(s\) \['falts'\]"):
            simulate_many([{"falts": []}], processes=1)
        with pytest.raises(ValueError, match=r"case\['monitor'\]: unknown key\(s\) \['flor'\]"):
            simulate_many([{"monitor": {"flor": 1.0}}], processes=1)
