"""The monitor blocks on other MultibodyPlants: Drake's Acrobot (one actuator on two
joints, B = [0; 1]) and cart-pole (a prismatic and a revolute joint)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

import drake_fdi
from drake_fdi import MonitorConfig, add_energy_monitor, default_simulator_config
from robots import OTHER_FRICTION, OTHER_PLANTS, add_driven_plant

MODELS = OTHER_PLANTS


def simulate_other_plant(name, faults, duration=6.0):
    builder = DiagramBuilder()
    plant, state, command = add_driven_plant(builder, name, faults)
    friction = OTHER_FRICTION
    monitor = add_energy_monitor(
        builder,
        plant,
        friction,
        state=state,
        commanded_actuation=command,
        config=MonitorConfig(window=0.5, floor=0.01),
    )
    logs = {
        "residual": LogVectorOutput(monitor.port("residual"), builder, 1 / 256),
        "detection_time": LogVectorOutput(monitor.port("detection_time"), builder, 1 / 256),
        "state": LogVectorOutput(state, builder, 1 / 256),
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    from pydrake.systems.analysis import ApplySimulatorConfig

    config = default_simulator_config()
    ApplySimulatorConfig(config, simulator)
    simulator.get_mutable_context().SetAccuracy(config.accuracy)  # for the witness
    plant.SetPositions(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), [0.3, 0.2]
    )
    simulator.AdvanceTo(duration)
    ctx = simulator.get_context()
    return plant, {k: log.FindLog(ctx).data().T for k, log in logs.items()}


@pytest.mark.sim
@pytest.mark.parametrize("name", sorted(MODELS))
def test_nominal_residual_is_zero_on_other_plants(name):
    plant, logs = simulate_other_plant(name, [])
    assert plant.num_actuators() == 1 and plant.num_velocities() == 2
    assert np.abs(logs["state"][:, 2:]).max() > 0.5  # it really moves
    assert np.abs(logs["residual"]).max() < 1e-5
    assert np.isnan(logs["detection_time"][-1, 0])


@pytest.mark.sim
@pytest.mark.parametrize("name", sorted(MODELS))
def test_injected_fault_detected_on_other_plants(name):
    fault = drake_fdi.IncreasedResistance(0, 0.5, start=3.0)  # actuator 0
    plant, logs = simulate_other_plant(name, [fault])
    t_d = logs["detection_time"][-1, 0]
    assert 3.0 <= t_d < 3.5
    assert np.abs(logs["residual"]).max() > 0.01  # above the floor: a real detection
