"""A study (slow, `pytest -m slow`): detection delay vs fault size, exact vs uncertain model."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
import sensitivity  # noqa: E402

sys.path.pop(0)


@pytest.mark.slow
def test_smaller_faults_take_longer_and_model_error_costs_sensitivity():
    rows = sensitivity.study(fractions=(0.01, 0.05, 0.2), joints=(0,))
    exact = [r for r in rows if r["model"] == "exact model"]
    delays = [r["detection_delay"] for r in exact]
    assert delays == sorted(delays, reverse=True) and delays[0] < 0.1
    for r in exact:
        assert r["identified"] == pytest.approx(r["fraction"], rel=1e-3)
    uncertain = {r["fraction"]: r for r in rows if r["model"] != "exact model"}
    assert uncertain[0.01]["detection_delay"] is None  # hidden by the model-error band
    assert uncertain[0.2]["detection_delay"] is not None
