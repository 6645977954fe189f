"""The public API: what the package exports, what examples import, what it leaves alone."""

import ast
import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import drake_fdi

ROOT = Path(__file__).resolve().parent.parent
MODULES = sorted(m.name for m in pkgutil.iter_modules(drake_fdi.__path__) if not m.ispkg)


def test_every_module_declares_what_it_exports():
    for name in MODULES:
        module = importlib.import_module(f"drake_fdi.{name}")
        assert hasattr(module, "__all__"), name
        missing = [n for n in module.__all__ if not hasattr(module, n)]
        assert not missing, (name, missing)


def test_package_exports_blocks_configs_and_entry_points_only():
    for name in drake_fdi.__all__:
        assert getattr(drake_fdi, name) is not None
        assert not name.startswith("_") and not name.isupper(), name  # no paper constants
    for block in (
        "EnergyResidual",
        "FaultIsolator",
        "MonitorConfig",
        "simulate_arm",
        "build_tracking_diagram",
        "Diagnosis",
        "Status",
    ):
        assert block in drake_fdi.__all__
    assert "PAPER_FRICTION" not in dir(drake_fdi) or "PAPER_FRICTION" not in drake_fdi.__all__


@pytest.mark.sim
def test_import_is_light_and_lazy():
    code = "import sys, drake_fdi; print(any(m.startswith('pydrake') for m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "False"


def test_examples_and_benchmarks_import_no_private_module():
    for path in [*ROOT.glob("examples/*.py"), *ROOT.glob("benchmarks/*.py")]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                parts = node.module.split(".")
                assert not any(p.startswith("_") for p in parts[1:]), (path.name, node.module)
                names = [a.name for a in node.names]
                assert not any(n.startswith("_") for n in names), (path.name, names)


@pytest.mark.sim
def test_plotting_leaves_the_matplotlib_backend_alone(tmp_path):
    code = (
        "import matplotlib\nmatplotlib.use('svg')\nimport drake_fdi.plotting\n"
        "import drake_fdi\n"
        f"r = drake_fdi.simulate_arm(duration=0.2)\n"
        f"drake_fdi.plotting.plot_residual(r, r'{tmp_path / 'r.png'}')\n"
        "print(matplotlib.get_backend())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "svg" and (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
