"""The examples run and say what they claim (the README's and the docs' code blocks:
tests/test_docs_pages.py)."""

import sys
from pathlib import Path

import pytest

import drake_fdi

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.sim
def test_own_diagram_example(tmp_path):
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import own_diagram
    finally:
        sys.path.pop(0)
    out = own_diagram.simulate()
    assert 3.0 <= out["detection_time"][-1, 0] < 4.0  # joint 2 rests on 3.0-3.25 s
    assert out["status"][-1, 0] == drake_fdi.Status.ISOLATED
    j = out["labels"].index("J2-f2")
    assert out["magnitude"][-1, j] == pytest.approx(0.05, rel=1e-3)
    assert out["diagnosis"].isolated_faults == pytest.approx({"J2-f2": 0.05}, rel=1e-3)
