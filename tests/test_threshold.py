"""EnergyThreshold: the corrected bound (18)-(19)."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

import drake_fdi
from drake_fdi import EnergyThreshold, relative_uncertainty_bounds
from drake_fdi._signals import delayed, windowed_difference
from drake_fdi.arm import PAPER_FRICTION, arm_gravity
from drake_fdi.model import scaled_inertia_context
from drake_fdi.monitor import MonitorConfig

MASS_ERROR, FRICTION_ERROR = 0.05, 0.2


def covering_bounds():
    """The threshold's relative bounds for the errors above: |e| / (1 - |e|)."""
    return MASS_ERROR / (1 - MASS_ERROR), FRICTION_ERROR / (1 - FRICTION_ERROR)


@pytest.fixture(scope="module")
def uncertain_run():
    return drake_fdi.simulate_arm(model_mass_error=MASS_ERROR, model_friction_error=FRICTION_ERROR)


def test_threshold_matches_its_formula_offline(uncertain_run, arm_plant):
    r = uncertain_run
    mass, fric = covering_bounds()
    context = scaled_inertia_context(arm_plant, 1.0 + MASS_ERROR)
    model_friction = PAPER_FRICTION.scaled(1.0 + FRICTION_ERROR)
    bounds = relative_uncertainty_bounds(
        arm_plant,
        model_friction,
        mass_error_bound=mass,
        friction_error_bound=fric,
        plant_context=context,
    )
    q, v, t = r["q"], r["v"], r.time
    kinetic = np.array([bounds["mass_bound"](qk) * vk @ vk for qk, vk in zip(q, v, strict=True)])
    g = np.abs(mass * np.array([arm_gravity(qk) for qk in q]) * 1.05)
    integrand = np.sum(np.abs(v) * (g + fric * np.abs(model_friction.torque(v))), axis=1)
    integral = np.concatenate([[0], np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(t))])
    expected = 0.5 * (kinetic + delayed(t, kinetic, 1.0)) + windowed_difference(t, integral, 1.0)
    expected += MonitorConfig().floor
    on_grid = np.abs(t * 64 - np.round(t * 64)) < 1e-9
    np.testing.assert_allclose(r["threshold"][on_grid, 0], expected[on_grid], rtol=2e-4)


def test_threshold_bounds_the_fault_free_residual(uncertain_run):
    r = uncertain_run
    assert np.all(np.abs(r["residual"][:, 0]) < r["threshold"][:, 0])


def test_printed_threshold_19_is_not_a_bound(uncertain_run, arm_plant):
    """The paper's (19) as printed (no ½, difference of kinetic terms, no |·|) goes
    negative and below |r_E| on the same run: why the block implements the derivation."""
    r = uncertain_run
    mass, fric = covering_bounds()
    t, q, v = r.time, r["q"], r["v"]
    sigma = mass * 14.5 * 1.05  # a constant Δσ >= max over q of 0.05 λ_max(H)
    vv = np.sum(v * v, axis=1)
    g = mass * np.abs(np.array([arm_gravity(qk) for qk in q])) * 1.05
    tau_f = fric * np.abs(PAPER_FRICTION.scaled(1.2).torque(v))
    integrand = np.sum(v * (g + tau_f), axis=1)  # q̇ᵀ(ΔG + Δτ_F), no absolute values
    integral = np.concatenate([[0], np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(t))])
    printed = sigma * (vv - delayed(t, vv, 1.0)) + windowed_difference(t, integral, 1.0)
    assert printed.min() < 0
    assert np.any(np.abs(r["residual"][:, 0]) > printed)


def test_constant_threshold_without_uncertainty(arm_plant):
    th = EnergyThreshold(arm_plant, window=1.0, floor=0.3)
    context = th.CreateDefaultContext()
    th.GetInputPort("state").FixValue(context, [0.1, 0.2, 3.0, -4.0])
    assert th.GetOutputPort("threshold").Eval(context)[0] == 0.3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(window=0.0), "window must be > 0"),
        (dict(window=1.0, mass_bound=-1.0), "mass_bound must be >= 0"),
        (dict(window=1.0, floor=-0.1), "floor must be >= 0"),
        (dict(window=1.0, gravity_bound=[1.0, -1.0]), "gravity_bound must be finite and >= 0"),
        (
            dict(window=1.0, friction_bound=[1.0, 1.0, 1.0]),
            "friction_bound must be a scalar or have length 2",
        ),
        (
            dict(window=1.0, friction_bound=lambda v: float(v[0])),
            "friction_bound must be a constant or a callable",
        ),
        (dict(window=1.0, gravity_bound=lambda q: np.ones(3)), "gravity_bound must return 2"),
    ],
)
def test_threshold_bad_input(arm_plant, kwargs, message):
    with pytest.raises(ValueError, match=message):
        EnergyThreshold(arm_plant, **kwargs)


def test_threshold_rejects_unfinalized_plant():
    with pytest.raises(ValueError, match="plant must be finalized"):
        EnergyThreshold(MultibodyPlant(0.0), window=1.0)
