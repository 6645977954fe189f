"""Shared fixtures (simulations are expensive, ~1-2 s each: run each once) and the check
that keeps the fast lane honest.

Tests that simulate (a Drake Simulator advances) or spawn processes carry the ``sim``
marker, so that ``pytest -m "not sim"`` runs the rest in seconds. A test without the
marker that simulates or spawns fails, saying so; a test that uses a fixture which
simulates (:data:`SIMULATING_FIXTURES`) gets the marker automatically.
"""

import multiprocessing.process
import subprocess

import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

import drake_fdi
from drake_fdi.arm import two_link_arm_urdf

#: Fixtures that run a simulation: a test using one is a ``sim`` test.
SIMULATING_FIXTURES = {
    "nominal_run",
    "max_torque",
    "locked_run",
    "arm_identification",
    "faulty_run",
    "paper_out",
    "arm_run",
    "uncertain_run",
    "ur5_efficiency_runs",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if SIMULATING_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.sim)
    # Long studies run only when asked for (-m slow): a -m expression that does not
    # name them (e.g. the fast lane, -m "not sim") leaves them out too.
    if "slow" not in (config.getoption("markexpr") or ""):
        slow = [item for item in items if item.get_closest_marker("slow")]
        if slow:
            config.hook.pytest_deselected(items=slow)
            items[:] = [item for item in items if not item.get_closest_marker("slow")]


@pytest.fixture(autouse=True)
def _sim_marker_is_honest(request, monkeypatch):
    """Fails a test not marked ``sim`` that advances a Simulator or starts a process."""
    if request.node.get_closest_marker("sim") is not None:
        yield
        return
    seen = []

    def watch(owner, name, what):
        original = getattr(owner, name)

        def watched(*args, **kwargs):
            seen.append(what)
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, watched)

    watch(Simulator, "AdvanceTo", "advances a Simulator")
    watch(subprocess.Popen, "__init__", "starts a subprocess")
    watch(multiprocessing.process.BaseProcess, "start", "starts a worker process")
    yield
    if seen:
        pytest.fail(f"this test {seen[0]} but is not marked @pytest.mark.sim", pytrace=False)


def make_arm_plant():
    """A standalone, finalized MultibodyPlant of the paper's arm (not in a diagram)."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(two_link_arm_urdf()))
    plant.Finalize()
    return plant


@pytest.fixture(scope="session")
def arm_plant():
    return make_arm_plant()


@pytest.fixture(scope="session")
def nominal_run():
    """The paper's 20 s scenario without faults (with the monitor chain)."""
    return drake_fdi.simulate_arm()
