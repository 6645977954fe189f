"""Sensing from Drake parts: encoders, noise, velocity from the measured positions."""

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_fdi.sensing import SensingConfig, add_sensing


def sense(q_of_t, *, duration=1.0, **config):
    """The sensing of a 1-joint state [q(t); q̇(t)] (a trajectory), its outputs logged."""
    t = np.linspace(0.0, duration, 2001)
    q = q_of_t(t)
    traj = PiecewisePolynomial.CubicShapePreserving(t, q[None, :])
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(traj, 1))
    command = builder.AddSystem(ConstantVectorSource([0.0]))
    sensing = add_sensing(
        builder,
        state=source.get_output_port(),
        command=command.get_output_port(),
        nq=1,
        nv=1,
        nu=1,
        config=SensingConfig(**config),
    )
    logs = {
        name: LogVectorOutput(port, builder, 1e-3)
        for name, port in (
            ("truth", source.get_output_port()),
            ("controller", sensing.controller_state),
            ("monitor", sensing.monitor_state),
            ("actuation", sensing.monitor_actuation),
        )
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    diagram.SetRandomContext(simulator.get_mutable_context(), RandomGenerator(3))
    simulator.AdvanceTo(duration)
    return {k: v.FindLog(simulator.get_context()).data().T for k, v in logs.items()}


@pytest.mark.sim
def test_quantization_and_noise_statistics():
    ticks = 2**10
    out = sense(lambda t: 0.7 * np.sin(3 * t), ticks_per_revolution=ticks, position_noise=0.0)
    # Sampled and held at 1 kHz: compare each held value with the truth at its instant.
    held, truth = out["controller"][1:, 0], out["truth"][:-1, 0]
    step = 2 * np.pi / ticks
    np.testing.assert_allclose(held / step, np.round(held / step), atol=1e-9)  # on ticks
    assert np.abs(held - truth).max() <= step + 1e-12
    noisy = sense(lambda t: 0.0 * t, ticks_per_revolution=0, position_noise=0.01, duration=4.0)
    samples = noisy["controller"][1::2, 0]
    assert abs(samples.mean()) < 0.002 and samples.std() == pytest.approx(0.01, rel=0.08)


@pytest.mark.sim
def test_velocity_is_estimated_from_the_measured_positions():
    out = sense(
        lambda t: 0.7 * np.sin(3 * t),
        ticks_per_revolution=2**18,
        position_noise=0.0,
        controller_cutoff=100.0,
        monitor_cutoff=10.0,
    )
    t = np.arange(len(out["truth"])) * 1e-3
    true_v = out["truth"][:, 1]
    # Bound: the lag (differencing h/2, the 100 Hz filter's time constant, the hold h)
    # times max |q̈| = 6.3 rad/s², plus one encoder tick per sample period.
    h, tick = 1e-3, 2 * np.pi / 2**18
    bound = 6.3 * (h / 2 + 1 / (2 * np.pi * 100.0) + h) + tick / h
    error = np.abs(out["controller"][100:, 1] - true_v[100:])
    assert error.max() < bound  # measured 0.031 rad/s of 0.037
    monitor = out["monitor"][:, 1]  # the 10 Hz aligned filter: smooth, lagging
    assert np.abs(monitor[200:] - true_v[200:]).max() < 0.6
    assert t[-1] == pytest.approx(1.0)
