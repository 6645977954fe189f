"""Shared fixtures: simulations are expensive (~1-2 s each), so run each once."""

import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

import drake_fdi
from drake_fdi.arm import two_link_arm_urdf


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
