import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

import drake_fdi
from drake_fdi import (
    FaultInjector,
    IncreasedResistance,
    LockedJoint,
    LossOfEfficiency,
    Vibration,
    make_fault,
)
from drake_fdi.injector import fault_actuation_expression

TAU = np.array([20.0, -8.0])
X = np.array([0.3, -0.4, 0.8, -1.5])  # q, v of the arm


def run_injector(plant, faults, duration=3.0, period=1 / 64):
    """Fault torques of a FaultInjector fed constant command and state."""
    builder = DiagramBuilder()
    injector = builder.AddSystem(FaultInjector(plant, faults))
    cmd = builder.AddSystem(ConstantVectorSource(TAU))
    state = builder.AddSystem(ConstantVectorSource(X))
    builder.Connect(cmd.get_output_port(), injector.GetInputPort("commanded_actuation"))
    builder.Connect(state.get_output_port(), injector.GetInputPort("state"))
    f_log = LogVectorOutput(injector.GetOutputPort("fault_actuation"), builder, period)
    u_log = LogVectorOutput(injector.GetOutputPort("actuation"), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    times = []
    simulator.set_monitor(lambda c: times.append(c.get_time()) or None)
    simulator.AdvanceTo(duration)
    ctx = simulator.get_context()
    f = f_log.FindLog(ctx)
    u = u_log.FindLog(ctx)
    return f.sample_times(), f.data().T, u.data().T, np.array(times)


def window_values(t, f, start, end):
    before = f[t < start - 1e-9]
    during = f[(t > start + 1e-9) & (t < end - 1e-9)]
    after = f[t > end + 1e-9]
    return before, during, after


def test_ports_are_named(arm_plant):
    inj = FaultInjector(arm_plant, [])
    assert [inj.get_input_port(i).get_name() for i in range(2)] == ["commanded_actuation", "state"]
    assert [inj.get_output_port(i).get_name() for i in range(2)] == ["actuation", "fault_actuation"]


@pytest.mark.parametrize(
    "fault, expected",
    [
        (IncreasedResistance(1, 4.0, start=1.0, end=2.0), [0.0, -4.0 * np.tanh(-150.0)]),
        (LossOfEfficiency(0, 0.25, start=1.0, end=2.0), [-0.25 * TAU[0], 0.0]),
        # Locked at its onset position: f = -tau - kd v (q = q_L for a constant state).
        (LockedJoint(0, start=1.0, end=2.0, damping=10.0), [-TAU[0] - 10.0 * X[2], 0.0]),
        (
            LockedJoint(1, start=1.0, end=2.0, position=0.0, stiffness=100.0, damping=0.0),
            [0.0, -TAU[1] - 100.0 * X[1]],
        ),
    ],
)
@pytest.mark.sim
def test_fault_torque_before_during_after(arm_plant, fault, expected):
    t, f, u, _ = run_injector(arm_plant, [fault])
    before, during, after = window_values(t, f, 1.0, 2.0)
    assert np.all(before == 0) and np.all(after == 0)
    np.testing.assert_allclose(during, np.tile(expected, (len(during), 1)), atol=1e-12)
    np.testing.assert_allclose(u, TAU + f, atol=1e-12)  # actuation = u + f


@pytest.mark.sim
def test_sine_vibration_follows_its_phase_from_onset(arm_plant):
    fault = Vibration(1, amplitude=3.0, frequency=2.0, start=1.0, end=2.0)
    t, f, _, _ = run_injector(arm_plant, [fault])
    _, during, after = window_values(t, f, 1.0, 2.0)
    td = t[(t > 1.0 + 1e-9) & (t < 2.0 - 1e-9)]
    np.testing.assert_allclose(during[:, 1], 3.0 * np.sin(2 * np.pi * 2.0 * (td - 1.0)), atol=1e-12)
    assert np.all(during[:, 0] == 0) and np.all(after == 0)


@pytest.mark.sim
def test_square_vibration_switches_at_exact_edges(arm_plant):
    fault = Vibration(0, amplitude=2.0, frequency=1.5, start=0.7, end=2.5, waveform="square")
    t, f, _, steps = run_injector(arm_plant, [fault])
    _, during, _ = window_values(t, f, 0.7, 2.5)
    td = t[(t > 0.7 + 1e-9) & (t < 2.5 - 1e-9)]
    np.testing.assert_allclose(during[:, 0], 2.0 * fault.square_level(td), atol=1e-12)
    assert set(np.unique(during[:, 0])) == {-2.0, 2.0}
    # The simulator stopped at every edge and at the switching instants exactly.
    for edge in [0.7, 0.7 + 1 / 3, 0.7 + 2 / 3, 2.5]:
        assert np.min(np.abs(steps - edge)) < 1e-12


@pytest.mark.sim
def test_switching_times_are_hit_exactly(arm_plant):
    fault = IncreasedResistance(0, 1.0, start=1.2345678, end=2.3456789)
    _, _, _, steps = run_injector(arm_plant, [fault])
    assert 1.2345678 in steps and 2.3456789 in steps


@pytest.mark.sim
def test_faults_superpose(arm_plant):
    faults = [
        IncreasedResistance(0, 4.0, start=0.5),
        LossOfEfficiency(0, 0.1, start=1.0),
        LossOfEfficiency(1, 0.2, start=1.5, end=2.5),
    ]
    t, f, _, _ = run_injector(arm_plant, faults)
    parts = [run_injector(arm_plant, [fault])[1] for fault in faults]
    np.testing.assert_allclose(f, sum(parts), atol=1e-12)
    k = np.searchsorted(t, 2.0)
    np.testing.assert_allclose(f[k], [-4.0 * np.tanh(80.0) - 2.0, 1.6], atol=1e-12)


def test_kernel_agrees_with_block_numerically():
    faults = [IncreasedResistance(1, 2.0, start=0.0), LossOfEfficiency(0, 0.5, start=0.0)]
    modes = np.array([1.0, 1.0, 0.0, 0.0])
    f = fault_actuation_expression(faults, [0, 1], [2, 3], 0.0, X, TAU, modes)
    np.testing.assert_allclose(f, [-10.0, -2.0 * np.tanh(-150.0)])


def test_labels_and_plain_data():
    assert IncreasedResistance(0, 1.0, start=10).label() == "J1-f1"
    assert LossOfEfficiency(1, 0.05, start=10).label(["base", "elbow"]) == "elbow-f2"
    assert make_fault("efficiency", actuator=1, fraction=0.05, start=10.0) == LossOfEfficiency(
        1, 0.05, 10.0
    )
    assert LossOfEfficiency(1, 0.05, 10.0).to_dict() == {
        "kind": "efficiency",
        "actuator": 1,
        "fraction": 0.05,
        "start": 10.0,
        "end": None,
    }


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: IncreasedResistance(0, 0.0, 1.0), r"magnitude must be in \(0, 1e\+06\], got 0.0$"),
        (lambda: IncreasedResistance(0, -2.0, 1.0), r"magnitude must be in \(0, 1e\+06\]"),
        (lambda: IncreasedResistance(0, float("nan"), 1.0), "magnitude must be a finite number"),
        (lambda: LossOfEfficiency(0, 0.0, 1.0), r"fraction must be in \(0, 1\]"),
        (lambda: LossOfEfficiency(0, 1.5, 1.0), r"fraction must be in \(0, 1\]"),
        (lambda: LossOfEfficiency(-1, 0.5, 1.0), "actuator must be a non-negative integer"),
        (lambda: LossOfEfficiency(0.5, 0.5, 1.0), "actuator must be a non-negative integer"),
        (lambda: LossOfEfficiency(0, 0.5, 2.0, end=1.0), r"end must be > start \(2.0 s\)"),
        (lambda: LossOfEfficiency(0, 0.5, 2.0, end=2.0), "end must be > start"),
        (lambda: LossOfEfficiency(0, 0.5, float("inf")), "start must be a finite number"),
        (lambda: LossOfEfficiency(0, 0.5, -1.0), "start must be >= 0"),
        (
            lambda: LockedJoint(0, 1.0, stiffness=0.0),
            r"stiffness must be in \(0, 1e\+09\], got 0.0$",
        ),
        (lambda: LockedJoint(0, 1.0, damping=-1.0), r"damping must be in \[0, 1e\+09\], got -1.0$"),
        (lambda: LockedJoint(0, 1.0, position=float("nan")), "position must be a finite"),
        (lambda: Vibration(0, 1.0, 0.0, 1.0), r"frequency must be in \(0, 10000\], got 0.0$"),
        (lambda: Vibration(0, -1.0, 1.0, 1.0), r"amplitude must be in \(0, 1e\+06\], got -1.0$"),
        (lambda: Vibration(0, 1.0, 1.0, 1.0, waveform="saw"), "waveform must be one of"),
        (lambda: make_fault("jam", actuator=0, start=1.0), "kind must be one of"),
        (
            lambda: make_fault("locked", actuator=0, start=1, size=2),
            r"unknown field\(s\) \['size'\]",
        ),
        (lambda: make_fault("vibration", actuator=0, amplitude=1, start=1), r"needs field\(s\)"),
    ],
)
def test_invalid_specs_raise_value_error_naming_the_field(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_injector_rejects_out_of_range_joint_and_non_faults(arm_plant):
    with pytest.raises(
        ValueError, match=r"faults\[0\]\.actuator must be an actuator index in \[0, 1\]"
    ):
        FaultInjector(arm_plant, [LossOfEfficiency(2, 0.5, 1.0)])
    with pytest.raises(ValueError, match=r"faults\[1\] must be a fault object"):
        FaultInjector(arm_plant, [LossOfEfficiency(0, 0.5, 1.0), "oops"])


# --- faults acting on the simulated arm ----------------------------------------------


@pytest.fixture(scope="module")
def locked_run():
    return drake_fdi.simulate_arm([LockedJoint(1, start=12.0)], duration=15.0, monitor=False)


def test_locked_joint_holds_its_onset_position(locked_run):
    r = locked_run
    k = np.searchsorted(r.time, 12.0)
    held = r["q"][k:, 1]
    assert np.abs(held - r["q"][k, 1]).max() < 1e-3
    assert abs(r["v"][k, 1]) > 0.9  # it was moving at 1 rad/s when it locked
    # ... while the PID pushes ever harder against the lock (integral wind-up).
    assert np.abs(r["commanded_actuation"][-1, 1]) > 10 * np.abs(r["commanded_actuation"][k, 1])


@pytest.mark.sim
def test_complete_power_loss_swings_freely():
    r = drake_fdi.simulate_arm([LossOfEfficiency(1, 1.0, start=10.0)], duration=12.0, monitor=False)
    after = r.time > 10.0 + 1e-9
    assert np.all(r["actuation"][after, 1] == 0.0)  # nothing reaches the joint
    assert np.abs(r["commanded_actuation"][after, 1]).max() > 50.0  # although the PID pushes
    error = np.abs(r["q_desired"][after, 1] - r["q"][after, 1])
    assert error.max() > 0.3  # the joint no longer follows the reference


def test_unfaulted_run_tracks_the_trajectory(nominal_run):
    r = nominal_run
    error = np.abs(r["q_desired"] - r["q"]).max(axis=0)
    assert np.all(error < 1e-2), error
    assert np.all(r["fault_actuation"] == 0)
    np.testing.assert_array_equal(r["actuation"], r["commanded_actuation"])
