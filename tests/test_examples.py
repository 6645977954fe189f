"""The README's snippet and the examples run and say what they claim."""

import contextlib
import io
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import drake_fdi

ROOT = Path(__file__).resolve().parent.parent


def run_readme_block(index: int) -> str:
    """Runs the README's ``index``-th python block; returns what it printed."""
    readme = (ROOT / "README.md").read_text()
    code = re.findall(r"```python\n(.*?)```", readme, flags=re.S)[index]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    return out.getvalue().strip()


@pytest.mark.sim
def test_readme_diagram_snippet_runs_and_identifies_the_fault():
    first, second = run_readme_block(0).splitlines()
    magnitudes = np.array(first.strip("[]").split(), dtype=float)
    np.testing.assert_allclose(magnitudes, [0, 0, 0, 0.05], atol=1e-4)
    assert second.startswith("fault detected at 3.5") and "isolated: J2-f2" in second


@pytest.mark.sim
def test_readme_any_plant_snippet_isolates_on_the_acrobot():
    line = run_readme_block(1)
    assert line.startswith("fault detected at 3.0"), line
    assert line.endswith("isolated: elbow-f1 (elbow: increased resistance, K = 0.5)"), line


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
