"""The generalized-momentum observer: its C(q, q̇)ᵀq̇ term, the residual against the injected
fault torque, per-joint isolation, other plants and bad inputs."""

import math

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, InitializeAutoDiff
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Sine

import drake_fdi
from drake_fdi import IsolatorConfig, MonitorConfig
from drake_fdi.arm import ARM_PARAMETERS, PAPER_FRICTION
from drake_fdi.momentum import MomentumBalance, filter_impulse
from drake_fdi.observer import (
    MomentumObserver,
    ObserverConfig,
    ObserverDiagnoser,
    add_momentum_observer,
)
from drake_fdi.patterns import FaultPatterns
from robots import OTHER_FRICTION, add_driven_plant

GAIN = 50.0
PERIOD = 1.0 / 256.0


@pytest.fixture(scope="module")
def arm():
    return drake_fdi.build_arm_diagram(monitor=False).plant


def random_states(n, nv, seed=0):
    rng = np.random.default_rng(seed)
    return np.hstack([rng.uniform(-np.pi, np.pi, (n, nv)), rng.uniform(-3, 3, (n, nv))])


def autodiff_coriolis_transpose(plant, x):
    """Ṁq̇ − C(q, q̇)q̇ with Ṁ the exact directional AutoDiffXd derivative of M along q̇."""
    nq = plant.num_positions()
    q, v = x[:nq], x[nq:]
    plant_ad = plant.ToAutoDiffXd()
    context_ad = plant_ad.CreateDefaultContext()
    plant_ad.SetPositions(context_ad, InitializeAutoDiff(q, v.reshape(-1, 1))[:, 0])
    plant_ad.SetVelocities(context_ad, np.array([AutoDiffXd(vi, [0.0]) for vi in v]))
    m_dot = np.array(
        [[e.derivatives()[0] for e in row] for row in plant_ad.CalcMassMatrix(context_ad)]
    )
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x)
    return m_dot @ v - plant.CalcBiasTerm(context)


def test_coriolis_transpose_matches_autodiff_closed_form_and_differences(arm):
    balance = MomentumBalance(arm, PAPER_FRICTION)
    x = random_states(20, 2)
    p, ct_v, tau_g = balance.terms(x)
    a = ARM_PARAMETERS
    q1, q2, v1, v2 = x.T
    closed = np.stack(
        [np.zeros(20), -a["m2"] * a["l1"] * a["lc2"] * np.sin(q2) * v1 * (v1 + v2)], 1
    )
    assert np.abs(ct_v - closed).max() < 1e-8
    for row, value in zip(x[:5], ct_v[:5], strict=True):
        assert np.abs(value - autodiff_coriolis_transpose(arm, row)).max() < 1e-8
    # Cᵀq̇ = ∂K/∂q: central differences of the kinetic energy (an independent route)
    context = arm.CreateDefaultContext()

    def kinetic(q, v):
        arm.SetPositionsAndVelocities(context, np.concatenate([q, v]))
        return arm.CalcKineticEnergy(context)

    step = 1e-6
    for row, value in zip(x[:5], ct_v[:5], strict=True):
        q, v = row[:2], row[2:]
        grad = [
            (kinetic(q + step * e, v) - kinetic(q - step * e, v)) / (2 * step) for e in np.eye(2)
        ]
        assert np.abs(value - grad).max() < 1e-6
    # p = M q̇, τ_g = −∂P/∂q
    m = drake_fdi.arm.arm_mass_matrix(x[0, :2])
    assert np.abs(p[0] - m @ x[0, 2:]).max() < 1e-9
    assert np.abs(tau_g[0] + drake_fdi.arm.arm_gravity(x[0, :2])).max() < 1e-9


def test_coriolis_transpose_on_a_ur5_matches_autodiff():
    from robots import add_ur5

    plant = add_ur5(DiagramBuilder())
    balance = MomentumBalance(plant, drake_fdi.CoulombViscousFriction(coulomb=1.0, viscous=0.5))
    for row in random_states(3, 6, seed=1):
        _, ct_v, _ = balance.terms(row)
        assert np.abs(ct_v - autodiff_coriolis_transpose(plant, row)).max() < 1e-7


def observed(faults=(), *, duration=4.2, **config):
    """The arm (noise-free, exact model) with the continuous chain's observer block;
    returns (result, samples) with its ``sample`` [t_k, valid, r, y] read after every
    update."""
    handles = drake_fdi.build_arm_diagram(
        list(faults),
        monitor_config=MonitorConfig(
            implementation="continuous", observe=True, observer=ObserverConfig(**config)
        ),
    )
    simulator = handles.create_simulator(None)
    simulator.Initialize()
    observer = handles.monitor.observer
    context = simulator.get_mutable_context()
    samples, t = [], 0.0
    while t < duration - 1e-12:
        t = min(t + PERIOD, duration)
        simulator.AdvanceTo(t)
        samples.append(
            observer.GetOutputPort("sample").Eval(observer.GetMyContextFromRoot(context)).copy()
        )
    result = handles.collect(context, wall_time=0.0)
    return result, np.array(samples)


@pytest.mark.sim
def test_nominal_observer_residual_is_zero():
    result, samples = observed(duration=6.0)
    r = samples[:, 2:4]
    max_torque = np.abs(result["commanded_actuation"]).max()
    assert max_torque > 50  # the arm works against gravity
    assert np.abs(r).max() <= 1e-6 * max_torque
    assert result.metadata["observer_diagnosis"]["status"] == "no fault"
    assert np.all(samples[:, 1] == 1.0)


@pytest.mark.sim
@pytest.mark.parametrize("label", ["J1-f1", "J1-f2", "J2-f1", "J2-f2"])
def test_residual_is_the_filtered_fault_torque_and_isolates(label):
    """r_a = K_O/(s + K_O) f through the sampled filter: K × the pattern's residual
    restarted at the onset (both exact for the sampled filter), to 1e-3 relative; the
    other joint stays ~0; the diagnoser isolates the pattern and identifies K."""
    actuator, kind = int(label[1]) - 1, label[-1]
    fault = (
        drake_fdi.IncreasedResistance(actuator, magnitude=8.0, start=2.0)
        if kind == "1"
        else drake_fdi.LossOfEfficiency(actuator, fraction=0.05, start=2.0)
    )
    result, samples = observed([fault])
    t, r, y = samples[:, 0], samples[:, 2:4], samples[:, 4:]
    j = ["J1-f1", "J1-f2", "J2-f1", "J2-f2"].index(label)
    k0 = int(np.argmin(np.abs(t - 2.0)))
    decay = np.exp(-GAIN * PERIOD) ** np.maximum(np.arange(len(t)) - k0, 0)
    expected = fault.size * (y[:, j] - decay * y[k0, j])
    after = np.arange(len(t)) >= k0
    scale = np.abs(expected[after]).max()
    assert scale > 0.3
    assert np.abs(r[after, actuator] - expected[after]).max() <= 1e-3 * scale
    assert np.abs(r[:, 1 - actuator]).max() <= 1e-3 * scale
    d = drake_fdi.Diagnosis.from_dict(result.metadata["observer_diagnosis"])
    assert 2.0 < d.detection_time < 2.01
    assert d.status == drake_fdi.Status.ISOLATED
    assert d.isolated_faults.keys() == {label}
    assert d.isolated_faults[label] == pytest.approx(fault.size, rel=1e-4)


@pytest.mark.sim
def test_offline_observer_matches_the_injected_fault_impulse(arm):
    fault = drake_fdi.LossOfEfficiency(0, fraction=0.05, start=2.0)
    result = drake_fdi.simulate_arm([fault], duration=4.0, monitor=False)
    t, x, u = result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]
    balance = MomentumBalance(arm, PAPER_FRICTION)
    e = balance.momentum_impulse(t, x, u)
    f = result["fault_actuation"]
    injected = np.concatenate(
        [[np.zeros(2)], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t)[:, None], 0)]
    )
    # both by the trapezoid at 1/1024 s: agree to its error on the PID's torque
    assert np.abs(e - injected).max() < 5e-3 * np.abs(injected).max()
    r = balance.observer_residual(t, x, u, gain=GAIN)
    assert np.abs(r - filter_impulse(t, injected, GAIN)).max() < 0.02 * np.abs(r).max()


@pytest.mark.sim
def test_locked_joint_reads_as_a_total_loss_of_efficiency():
    """A lock holds the joint against the actuator: its torque −u_a − k_p(q − q_L) − k_d q̇
    cancels u_a, which the observer sees as the f2 pattern with K ≈ 1."""
    result, _ = observed([drake_fdi.LockedJoint(0, start=2.0)])
    d = drake_fdi.Diagnosis.from_dict(result.metadata["observer_diagnosis"])
    assert 2.0 <= d.detection_time < 2.02
    assert d.isolated_faults.keys() == {"J1-f2"}
    assert d.isolated_faults["J1-f2"] == pytest.approx(1.0, abs=0.01)


def simulate_other_plant(name, faults, duration=4.0):
    builder = DiagramBuilder()
    plant, state, command = add_driven_plant(builder, name, faults)
    observer, diagnoser = add_momentum_observer(
        builder,
        plant,
        OTHER_FRICTION,
        state=state,
        commanded_actuation=command,
        config=ObserverConfig(threshold=0.05),
        rule=IsolatorConfig(horizon=1.0),
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    plant.SetPositions(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), [0.3, 0.2]
    )
    samples, t = [], 0.0
    context = simulator.get_mutable_context()
    while t < duration - 1e-12:
        t += PERIOD
        simulator.AdvanceTo(t)
        samples.append(
            observer.GetOutputPort("sample").Eval(observer.GetMyContextFromRoot(context)).copy()
        )
    return plant, np.array(samples), diagnoser.diagnose(context)


@pytest.mark.sim
@pytest.mark.parametrize("name", ["acrobot", "cart_pole"])
def test_observer_on_other_plants(name):
    """Acrobot: B = [0; 1] and joint damping; cart-pole: a prismatic joint (N)."""
    plant, samples, d = simulate_other_plant(name, [])
    assert np.abs(samples[:, 2:4]).max() < 1e-5
    assert not d.detected
    fault = drake_fdi.IncreasedResistance(0, 0.5, start=2.0)
    plant, samples, d = simulate_other_plant(name, [fault])
    column = np.asarray(plant.MakeActuationMatrix())[:, 0]
    joint = int(np.flatnonzero(column)[0])
    r = samples[:, 2:4]
    assert np.abs(r[:, joint]).max() > 0.4  # ≈ the 0.5 N m (N) fault, filtered
    assert np.abs(r[:, 1 - joint]).max() < 1e-4
    assert 2.0 <= d.detection_time < 2.05
    assert d.status == drake_fdi.Status.ISOLATED
    (label,) = d.isolated_faults
    assert label.endswith("-f1")
    assert d.isolated_faults[label] == pytest.approx(0.5, rel=0.02)


@pytest.mark.sim
def test_invalid_measurements_pause_and_restart_the_observer():
    from test_robustness import Corrupt

    builder = DiagramBuilder()  # a swinging arm (no torque), its state corrupted on [1, 1.05)
    plant = drake_fdi.add_two_link_arm(builder)
    corrupt = builder.AddSystem(Corrupt(4, 1.0, 1.05))
    builder.Connect(plant.get_state_output_port(), corrupt.get_input_port())
    friction = builder.AddSystem(drake_fdi.JointFriction(plant, PAPER_FRICTION))
    builder.Connect(plant.get_state_output_port(), friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_applied_generalized_force_input_port())
    zero = builder.AddSystem(Sine(amplitude=0.0, frequency=1.0, phase=0.0, size=2))
    builder.Connect(zero.get_output_port(0), plant.get_actuation_input_port())
    observer, diagnoser = add_momentum_observer(
        builder,
        plant,
        PAPER_FRICTION,
        state=corrupt.get_output_port(),
        commanded_actuation=zero.get_output_port(0),
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), [0.3, -0.2])
    samples, t = [], 0.0
    while t < 2.0 - 1e-12:
        t += PERIOD
        simulator.AdvanceTo(t)
        samples.append(
            observer.GetOutputPort("sample").Eval(observer.GetMyContextFromRoot(context)).copy()
        )
    s = np.array(samples)
    bad = (s[:, 0] > 1.0) & (s[:, 0] <= 1.05 + PERIOD)
    assert np.all(s[bad, 1] == 0.0) and np.all(np.isnan(s[bad, 2:4]))
    good = s[:, 1] == 1.0
    assert good[s[:, 0] > 1.1].all()
    assert np.abs(s[good, 2:4]).max() < 1e-3  # restarted clean (a fast free swing: ~2e-4 N m)
    health = observer.health(context)
    assert health["interruptions"] == 1 and health["live"]
    assert health["invalid_time"] == pytest.approx(0.05, abs=2e-3)
    assert not diagnoser.diagnose(context).detected


def test_bad_observer_options_are_rejected(arm):
    with pytest.raises(ValueError, match=r"gain must be in \(0, 10000\], got 0.0"):
        MomentumObserver(arm, PAPER_FRICTION, gain=0.0)
    with pytest.raises(ValueError, match=r"gain must be in \(0, 10000\], got -5.0"):
        MomentumObserver(arm, PAPER_FRICTION, gain=-5.0)
    with pytest.raises(ValueError, match=r"gain × sample_period must be <= 1"):
        MomentumObserver(arm, PAPER_FRICTION, gain=500.0, sample_period=0.01)
    with pytest.raises(ValueError, match="gain must be a finite number"):
        MomentumObserver(arm, PAPER_FRICTION, gain=math.nan)
    with pytest.raises(ValueError, match="plant must be a MultibodyPlant"):
        MomentumObserver("arm", PAPER_FRICTION)
    with pytest.raises(ValueError, match=r"joint_thresholds must have length 2, got length 3"):
        ObserverDiagnoser(
            MomentumObserver(arm, PAPER_FRICTION), ObserverConfig(joint_thresholds=[0.1, 0.1, 0.1])
        )
    with pytest.raises(ValueError, match=r"joint_thresholds\[1\] must be > 0"):
        ObserverConfig(joint_thresholds=[0.1, 0.0]).validate()
    with pytest.raises(ValueError, match="observer must be a MomentumObserver"):
        ObserverDiagnoser(arm)
    with pytest.raises(ValueError, match=r"sample_period must be >= 1e-05 s \(100 kHz\)"):
        MomentumObserver(arm, PAPER_FRICTION, sample_period=1e-300)
    with pytest.raises(ValueError, match=r"ObserverDiagnoser: gain is the observer's \(50.0\)"):
        ObserverDiagnoser(MomentumObserver(arm, PAPER_FRICTION), gain=1.0)
    with pytest.raises(ValueError, match=r"joint_thresholds must be a list of 2 thresholds"):
        ObserverConfig(joint_thresholds=0.5).thresholds(2)
    patterns = FaultPatterns(arm).add("mine", lambda x, u: x[..., 2] * 0.0)
    with pytest.raises(ValueError, match=r"patterns \['mine'\] are given by their power only"):
        MomentumObserver(arm, PAPER_FRICTION, patterns=patterns)
    discrete = MultibodyPlant(0.001)
    Parser(discrete).AddModels(str(drake_fdi.arm.two_link_arm_urdf()))
    discrete.Finalize()
    with pytest.raises(ValueError, match="MomentumObserver: plant is discrete"):
        MomentumObserver(discrete, PAPER_FRICTION)
    balance = MomentumBalance(arm, PAPER_FRICTION)
    with pytest.raises(ValueError, match=r"x must have shape \(4,\) or \(N, 4\), got \(3,\)"):
        balance.terms(np.zeros(3))
    with pytest.raises(ValueError, match="x must be finite"):
        balance.terms([0.0, math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="gain must be > 0"):
        balance.observer_residual([0, 1], np.zeros((2, 4)), np.zeros((2, 2)), gain=0)


def test_joint_thresholds_may_be_an_array():
    """What calibrate_observer_thresholds returns, before and after validate()."""
    config = ObserverConfig(joint_thresholds=np.array([0.2, 0.3]))
    np.testing.assert_array_equal(config.thresholds(2), [0.2, 0.3])
    config.validate()
    assert config.joint_thresholds == [0.2, 0.3]
    np.testing.assert_array_equal(config.thresholds(2), [0.2, 0.3])
    empty = ObserverConfig(joint_thresholds=np.array([]))
    np.testing.assert_array_equal(empty.thresholds(2), [0.1, 0.1])
    empty.validate()
    assert empty.joint_thresholds == []
    with pytest.raises(ValueError, match=r"joint_thresholds must have length 2, got length 3"):
        ObserverConfig(joint_thresholds=np.array([0.1, 0.1, 0.1])).thresholds(2)
    with pytest.raises(ValueError, match=r"joint_thresholds\[1\] must be > 0"):
        ObserverConfig(joint_thresholds=np.array([0.1, 0.0])).validate()
    with pytest.raises(ValueError, match=r"joint_thresholds must be a list of thresholds > 0"):
        ObserverConfig(joint_thresholds=0.5).validate()


@pytest.mark.sim
def test_observer_thresholds_from_nominal_data(arm):
    """Calibrated on one nominal run of a monitor whose masses are 5 % off: no alarm on
    another nominal run along another path, a 5 % loss of efficiency on J2 detected."""
    from drake_fdi.arm import ARM_INITIAL_POSITION, paper_trajectory
    from drake_fdi.model import scaled_inertia_context

    prior = scaled_inertia_context(arm, 1.05)
    model = drake_fdi.EnergyModel.of_plant(arm, PAPER_FRICTION, prior)
    nominal = drake_fdi.simulate_arm(monitor=False, duration=8.0)
    log = (nominal.time, np.hstack([nominal["q"], nominal["v"]]), nominal["commanded_actuation"])
    exact = drake_fdi.calibrate_observer_thresholds(arm, *log, model=PAPER_FRICTION)
    thresholds = drake_fdi.calibrate_observer_thresholds(arm, *log, model=model)
    assert max(exact) < 0.05  # the exact model: the quadrature of a 1 kHz log
    assert min(thresholds) > 10 * max(exact)  # the mass error, seen by the observer
    config = MonitorConfig(observe=True, observer=ObserverConfig(joint_thresholds=thresholds))
    path = paper_trajectory(ARM_INITIAL_POSITION + np.array([0.4, -0.3]))
    other = drake_fdi.simulate_arm(
        duration=8.0, trajectory=path, monitor_config=config, monitor_model=model
    )
    assert other.metadata["observer_diagnosis"]["status"] == "no fault"
    fault = drake_fdi.LossOfEfficiency(1, fraction=0.3, start=4.0)
    faulty = drake_fdi.simulate_arm(
        [fault], duration=8.0, monitor_config=config, monitor_model=model
    )
    d = drake_fdi.Diagnosis.from_dict(faulty.metadata["observer_diagnosis"])
    assert 4.0 < d.detection_time < 5.0
    with pytest.raises(ValueError, match=r"gain must be in \(0, 10000\], got 1000000.0"):
        drake_fdi.calibrate_observer_thresholds(arm, *log, model=model, gain=1e6)


def test_the_observer_names_one_fault_for_one_by_default():
    """Its parsimony (0.02) is its own; the energy isolator keeps every pattern its
    stepwise test admits (the paper's pair J1-f1 + J2-f2: the 5 % loss adds less)."""
    from drake_fdi.config import IsolatorConfig, ObserverConfig
    from drake_fdi.kernel import MonitorKernel

    assert ObserverConfig().parsimony == 0.02 and IsolatorConfig().parsimony == 0.0
    assert IsolatorConfig().rule(parsimony=0.02)["parsimony"] == 0.02
    with pytest.raises(ValueError, match=r"^parsimony must be in \[0, 0.99\], got -1"):
        ObserverConfig(parsimony=-1).validate()
    arm = drake_fdi.build_arm_diagram(monitor=False).plant
    kernel = MonitorKernel(arm, PAPER_FRICTION, config=drake_fdi.MonitorConfig(observe=True))
    assert kernel._obs_rule["parsimony"] == 0.02 and kernel._rule["parsimony"] == 0.0
