import numpy as np
import pytest

from drake_fdi.parallel import simulate_many


@pytest.mark.sim
def test_simulate_many_in_process_keeps_order_and_options():
    cases = [
        {"faults": [dict(kind="efficiency", actuator=1, fraction=0.2, start=1.0)], "duration": 2.0},
        {"faults": [], "duration": 1.5, "monitor": {"floor": 0.5}},
    ]
    seen = []
    first, second = simulate_many(cases, processes=1, progress=lambda d, n, c: seen.append(d))
    assert seen == [1, 2]
    assert first.time[-1] == pytest.approx(2.0) and second.time[-1] == pytest.approx(1.5)
    assert np.all(second["threshold"] == 0.5)
    assert np.abs(first["fault_actuation"][:, 1]).max() > 0


def test_simulate_many_rejects_no_processes():
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match=f"processes must be an integer >= 1, got {bad}"):
            simulate_many([], processes=bad)


def test_unknown_case_keys_are_named():
    with pytest.raises(ValueError, match=r"case: unknown key\(s\) \['falts'\]"):
        simulate_many([{"falts": []}], processes=1)
    with pytest.raises(ValueError, match=r"case\['monitor'\]: unknown key\(s\) \['flor'\]"):
        simulate_many([{"monitor": {"flor": 1.0}}], processes=1)
