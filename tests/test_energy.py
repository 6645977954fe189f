"""EnergyResidual: eqs. (15)-(16) against ground truth on the paper's arm."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from scipy.integrate import cumulative_simpson

import drake_fdi
from drake_fdi import (
    EnergyBalance,
    EnergyResidual,
    IncreasedResistance,
    LockedJoint,
    LossOfEfficiency,
    Vibration,
)
from drake_fdi._signals import windowed_difference
from drake_fdi.arm import PAPER_FRICTION


def injected_energy(result, fault):
    """Ground truth ∫ q̇ᵀ f dξ of one fault from the logged fault torque and velocity.

    Drake publishes before it updates, so the log holds the left limit (f = 0) at the
    onset: the integral starts there from the right limit, evaluated with the fault's
    own kernel, and runs over the smooth part with Simpson's rule (O(h⁴)). The arm has
    B = I: actuator j drives joint j.
    """
    t, q, v = result.time, result["q"], result["v"]
    f, tau = result["fault_actuation"], result["commanded_actuation"]
    p = np.sum(v * f, axis=1)
    k = np.flatnonzero(np.abs(t - fault.start) < 1e-12)[0]
    j = fault.actuator
    p[k] = v[k, j] * fault.torque(t[k], q[k, j], v[k, j], tau[k, j], q[k, j])
    truth = np.zeros_like(t)
    truth[k:] = cumulative_simpson(p[k:], x=t[k:], initial=0.0)
    return truth


def test_exact_model_residual_is_zero_without_faults(nominal_run):
    """max |r_E| ≤ 1e-5 J with the default RK3 (accuracy 1e-5, steps ≤ 1/1024 s;
    measured 6.6e-8 J)."""
    r = nominal_run
    assert np.abs(r["residual"]).max() < 1e-5
    assert np.abs(r["fault_energy"]).max() < 1e-5
    assert r["detected"][-1, 0] == 0 and np.isnan(r["detection_time"][-1, 0])


@pytest.mark.parametrize(
    "faults, options",
    [
        ([LossOfEfficiency(0, 0.05, 10.0)], {}),
        ([IncreasedResistance(1, 3.0, 10.0)], {}),
        ([Vibration(1, 2.0, 2.0, 10.0)], {}),
        # A softer lock, so that 4 kHz logs (and the monitor's samples) resolve its
        # transient for the ground truth.
        (
            [LockedJoint(1, 2.0, stiffness=2e4, damping=300.0)],
            dict(
                duration=4.0,
                log_period=1 / 4096,
                monitor_config=drake_fdi.MonitorConfig(sample_period=1 / 4096),
            ),
        ),
    ],
    ids=["efficiency", "resistance", "vibration", "locked"],
)
@pytest.mark.sim
def test_fault_energy_equals_injected_energy(faults, options):
    r = drake_fdi.simulate_arm(faults, **options)
    truth = injected_energy(r, faults[0])
    w = r["fault_energy"][:, 0]
    assert abs(truth[-1]) > 0.1  # a real signal
    assert np.abs(w - truth).max() <= 1e-4 * abs(truth[-1])


@pytest.mark.sim
def test_residual_is_the_windowed_fault_energy():
    r = drake_fdi.simulate_arm([IncreasedResistance(0, 10.0, 10.0)], duration=13.0)
    w, res = r["fault_energy"][:, 0], r["residual"][:, 0]
    expected = windowed_difference(r.time, w, 1.0)
    # Exact at the window's sampling instants (every 1/64 s) ...
    on_grid = np.abs(r.time * 64 - np.round(r.time * 64)) < 1e-9
    np.testing.assert_allclose(res[on_grid], expected[on_grid], rtol=0, atol=1e-9)
    # ... and linearly interpolated in between: the error is largest where t - T crosses
    # the onset kink of W (slope 0 -> ~10 W): at most h * |ΔW'| / 4 = 0.04 J, once.
    err = np.abs(res - expected)
    assert err.max() < 0.04
    assert err[r.time > 11.05].max() < 1e-3
    k = np.searchsorted(r.time, 12.5)
    assert res[k] == pytest.approx(w[k] - w[np.searchsorted(r.time, 11.5)], abs=1e-9)


def test_offline_kernel_matches_block(nominal_run):
    """EnergyBalance.fault_energy on the logs equals the block's W to the log's O(h²)."""
    handles = drake_fdi.build_arm_diagram(monitor=False)
    balance = EnergyBalance(handles.plant, PAPER_FRICTION)
    r = drake_fdi.simulate_arm([LossOfEfficiency(1, 0.05, 10.0)], duration=14.0)
    offline = balance.fault_energy(r.time, np.hstack([r["q"], r["v"]]), r["commanded_actuation"])
    assert np.abs(offline - r["fault_energy"][:, 0]).max() < 2e-3


def test_the_friction_keyword_still_names_the_model_with_a_warning(arm_plant):
    """``EnergyBalance(plant, friction=...)`` (0.2.0's name) is ``model=`` for one release:
    it warns, naming the new keyword, and gives the same residual; both at once is an
    error."""
    from drake_fdi._deprecation import DrakeFdiDeprecationWarning

    t = np.linspace(0.0, 3.0, 301)
    x = np.column_stack([np.sin(t), np.cos(2 * t), np.cos(t), -2 * np.sin(2 * t)])
    u = np.column_stack([5 * np.sin(3 * t), np.cos(t)])
    model = drake_fdi.EnergyModel.prior(arm_plant, PAPER_FRICTION, mass_error=0.05)
    for given in (PAPER_FRICTION, model):
        expected = EnergyBalance(arm_plant, model=given).residual(t, x, u, window=1.0)
        with pytest.warns(DrakeFdiDeprecationWarning, match=r"EnergyBalance\(friction=\).*model="):
            old = EnergyBalance(arm_plant, friction=given)
        np.testing.assert_array_equal(old.residual(t, x, u, window=1.0), expected)
    assert np.abs(expected).max() > 1e-3  # the model's mass error shows: a real comparison
    with pytest.raises(TypeError, match="both friction= .*and model="):
        EnergyBalance(arm_plant, friction=PAPER_FRICTION, model=PAPER_FRICTION)


def test_offline_kernel_rejects_malformed_logs(arm_plant):
    balance = EnergyBalance(arm_plant, PAPER_FRICTION)
    t = np.linspace(0, 1, 5)
    with pytest.raises(ValueError, match=r"u must have shape \(5, 2\), got \(5, 1\)"):
        balance.fault_energy(t, np.zeros((5, 4)), np.zeros((5, 1)))


def test_ports_and_bad_input(arm_plant):
    block = EnergyResidual(arm_plant, PAPER_FRICTION, window=1.0)
    assert [block.get_input_port(i).get_name() for i in range(2)] == [
        "state",
        "commanded_actuation",
    ]
    assert [block.get_output_port(i).get_name() for i in range(2)] == ["fault_energy", "residual"]
    assert block.get_input_port(0).size() == 4 and block.get_input_port(1).size() == 2
    for window, message in [
        (0.0, "window must be > 0"),
        (-1.0, "window must be > 0"),
        (float("nan"), "window must be a finite number"),
        (0.01, "window must be a positive integer multiple"),
        (1 / 64, "window must span at least 2 sample periods"),
    ]:
        with pytest.raises(ValueError, match=message):
            EnergyResidual(arm_plant, PAPER_FRICTION, window=window)
    with pytest.raises(ValueError, match="friction has 3 per-joint values but the plant has 2"):
        EnergyResidual(arm_plant, drake_fdi.CoulombViscousFriction([1, 1, 1], 1), window=1.0)
    with pytest.raises(ValueError, match="plant must be finalized"):
        EnergyResidual(MultibodyPlant(0.0), PAPER_FRICTION, window=1.0)


def test_wrong_port_sizes_are_rejected_by_drake(arm_plant):
    builder = DiagramBuilder()
    block = builder.AddSystem(EnergyResidual(arm_plant, PAPER_FRICTION, window=1.0))
    from pydrake.systems.primitives import ConstantVectorSource

    source = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    with pytest.raises(RuntimeError, match="size"):
        builder.Connect(source.get_output_port(), block.GetInputPort("commanded_actuation"))
