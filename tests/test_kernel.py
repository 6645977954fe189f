"""The sampled monitor's kernel: one computation for a simulation, a log and a stream."""

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

import drake_fdi
from drake_fdi import MonitorConfig, ObserverConfig, Status, analyze_log
from drake_fdi._lagrangian import Lagrangian
from drake_fdi.arm import PAPER_FRICTION
from drake_fdi.kernel import MonitorKernel, ThresholdModel
from drake_fdi.momentum import MomentumBalance
from robots import UR5_URDF, find_robot_file, simulate_ur5

FAULT = drake_fdi.IncreasedResistance(0, 10.0, start=2.0)


def log_of(result):
    return result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]


def assert_same_diagnosis(a, b, tol):
    assert a.status == b.status and a.partial == b.partial
    assert a.detection_time == pytest.approx(b.detection_time, abs=tol)
    np.testing.assert_allclose(a.correlation, b.correlation, atol=tol)
    np.testing.assert_allclose(a.magnitude, b.magnitude, atol=tol)
    np.testing.assert_allclose(a.best_fit, b.best_fit, atol=tol)
    assert a.fit_quality == pytest.approx(b.fit_quality, abs=tol)


@pytest.fixture(scope="module")
def on_samples():
    """The monitor fed the trapezoid of its samples (what a log gives)."""
    return drake_fdi.simulate_arm(
        [FAULT], duration=4.5, monitor_config=MonitorConfig(supplied_energy="samples")
    )


@pytest.mark.sim
def test_online_and_offline_agree_to_round_off_on_the_same_samples(on_samples, arm_plant):
    offline = analyze_log(arm_plant, *log_of(on_samples), model=PAPER_FRICTION)
    online = on_samples.diagnosis
    assert online.status == Status.ISOLATED and online.isolated_faults.keys() == {"J1-f1"}
    assert_same_diagnosis(offline.diagnosis, online, 1e-9)
    np.testing.assert_allclose(offline["residual"], on_samples["residual"], atol=1e-9)


@pytest.mark.sim
def test_the_result_does_not_depend_on_how_samples_are_cut(on_samples, arm_plant):
    t, x, u = log_of(on_samples)
    kernel = MonitorKernel(arm_plant, PAPER_FRICTION, config=MonitorConfig())
    diagnoses = []
    for size in (1, 7, 16, 333, len(t)):
        state = kernel.initial_state()
        for i in range(0, len(t), size):
            kernel.update(state, t[i : i + size], x[i : i + size], u[i : i + size])
        diagnoses.append(kernel.diagnosis(state))
    for d in diagnoses[1:]:
        assert_same_diagnosis(d, diagnoses[0], 1e-12)
    assert diagnoses[0].isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-4)


@pytest.mark.sim
def test_the_continuous_supplied_energy_differs_by_the_samples_quadrature(arm_plant):
    """With the supplied energy integrated by the simulator (the default), the offline
    analysis of the logged samples differs by the trapezoid's error at 1/1024 s: measured
    max |ΔW| 8e-4 J and |Δr_E| 1.2e-4 J on the paper's run (2e-5 J on the UR5 run below),
    no change in the verdict beyond 1e-4 relative."""
    online = drake_fdi.simulate_arm([FAULT], duration=4.5)
    offline = analyze_log(arm_plant, *log_of(online), model=PAPER_FRICTION)
    before = online.time < 2.0
    assert np.abs(online["residual"][before]).max() < 1e-6  # exact, noise-free
    assert np.abs(offline["residual"][before]).max() < 2e-4  # the trapezoid's error
    d_on, d_off = online.diagnosis, offline.diagnosis
    assert d_off.isolated_faults.keys() == d_on.isolated_faults.keys() == {"J1-f1"}
    assert d_off.isolated_faults["J1-f1"] == pytest.approx(d_on.isolated_faults["J1-f1"], 1e-4)
    assert d_off.detection_time == pytest.approx(d_on.detection_time, abs=2e-4)


@pytest.mark.sim
def test_ur5_online_and_offline_agree():
    fault = drake_fdi.LossOfEfficiency(1, 0.3, 3.0)
    online = simulate_ur5([fault], duration=4.0)
    from drake_fdi.logs import plant_from_urdf

    plant = plant_from_urdf(find_robot_file(UR5_URDF))
    from robots import UR5_FRICTION

    offline = analyze_log(plant, *log_of(online), model=UR5_FRICTION)
    assert np.abs(online["residual"][online.time < 3.0]).max() < 1e-5
    assert np.abs(offline["residual"][online.time < 3.0]).max() < 1e-4
    label = "shoulder_lift_joint-f2"
    assert online.diagnosis.isolated_faults.keys() == {label}
    assert offline.diagnosis.isolated_faults[label] == pytest.approx(0.3, rel=2e-3)


def arm_with_block(faults, config):
    """The paper's arm wired by hand, with add_energy_monitor's SampledMonitor block."""
    from pydrake.systems.controllers import PidController
    from pydrake.systems.primitives import TrajectorySource

    from drake_fdi.arm import paper_trajectory

    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    friction = builder.AddSystem(drake_fdi.JointFriction(plant, PAPER_FRICTION))
    pid = builder.AddSystem(PidController(kp=[1e4, 4e3], ki=[1e4, 4e3], kd=[600, 200]))
    source = builder.AddSystem(TrajectorySource(paper_trajectory(), 1))
    injector = builder.AddSystem(drake_fdi.FaultInjector(plant, faults))
    state, command = plant.get_state_output_port(), pid.get_output_port_control()
    builder.Connect(state, friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_applied_generalized_force_input_port())
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(source.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(command, injector.GetInputPort("commanded_actuation"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("actuation"), plant.get_actuation_input_port())
    monitor = drake_fdi.add_energy_monitor(
        builder, plant, PAPER_FRICTION, state=state, commanded_actuation=command, config=config
    )
    log = LogVectorOutput(monitor.port("detected"), builder, 1 / 64)
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(drake_fdi.default_simulator_config(), simulator)
    context = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), [-np.pi / 2, 0.0])
    return simulator, monitor, log


@pytest.mark.sim
def test_the_block_in_a_users_diagram_decides_as_the_simulation_harness(on_samples):
    """add_energy_monitor's SampledMonitor (a C++ ring of samples, one Python event per
    batch) and build_tracking_diagram's log-fed monitor give the same verdict; the
    block's ``detected`` output turns on at the end of the batch that holds t_F (a
    logger publishes before the discrete updates of its instant: the next log sample)."""
    config = MonitorConfig(supplied_energy="samples")
    simulator, monitor, log = arm_with_block([FAULT], config)
    simulator.AdvanceTo(4.5)
    context = simulator.get_context()
    block = monitor.diagnose(context)
    assert_same_diagnosis(block, on_samples.diagnosis, 1e-9)
    t, detected = log.FindLog(context).sample_times(), log.FindLog(context).data()[0]
    first = t[np.flatnonzero(detected > 0.5)[0]]
    assert block.detection_time < first <= block.detection_time + config.batch_period + 1 / 64


def test_lagrangian_terms_are_the_plants(arm_plant):
    from drake_fdi.logs import plant_from_urdf

    for plant in (arm_plant, plant_from_urdf(find_robot_file(UR5_URDF))):
        context = plant.CreateDefaultContext()
        lagrangian = Lagrangian(plant, context)
        n = plant.num_positions()
        x = np.random.default_rng(3).normal(size=(12, 2 * n))
        energy, p, part = lagrangian.momentum_terms(x)
        mass, gravity = lagrangian.mass_matrix(x[:, :n]), lagrangian.gravity(x[:, :n])
        balance = MomentumBalance(plant, PAPER_FRICTION.for_plant(plant))
        p_ref, ct_v, tau_g = balance.terms(x)
        for k, row in enumerate(x):
            plant.SetPositionsAndVelocities(context, row)
            e = plant.CalcKineticEnergy(context) + plant.CalcPotentialEnergy(context)
            assert energy[k] == pytest.approx(e, abs=1e-12 * max(1.0, abs(e)))
            np.testing.assert_allclose(mass[k], plant.CalcMassMatrix(context), atol=1e-12)
            np.testing.assert_allclose(
                gravity[k], -plant.CalcGravityGeneralizedForces(context), atol=1e-11
            )
        np.testing.assert_allclose(p, p_ref, atol=1e-12)
        # MomentumBalance's central difference of M leaves ~1e-9 N m; the complex step none
        np.testing.assert_allclose(part, ct_v + tau_g, atol=1e-8)


@pytest.mark.sim
def test_model_error_threshold_is_the_continuous_blocks():
    """ThresholdModel's th(t) (eqs. 18–19, batched M(q) and G(q)) equals EnergyThreshold's
    at the decision instants of the same run."""
    options = dict(duration=3.0, model_mass_error=0.05, model_friction_error=0.2)
    sampled = drake_fdi.simulate_arm(**options)
    continuous = drake_fdi.simulate_arm(
        **options, monitor_config=MonitorConfig(implementation="continuous")
    )
    on_grid = np.abs(sampled.time * 128 - np.round(sampled.time * 128)) < 1e-9
    th_s, th_c = sampled["threshold"][on_grid, 0], continuous["threshold"][on_grid, 0]
    assert th_c.max() > 1.0  # a real band
    np.testing.assert_allclose(th_s, th_c, rtol=2e-3, atol=1e-3)


def test_threshold_model_checks_its_fields():
    for kwargs, message in [
        (dict(floor=-1.0), "floor must be >= 0"),
        (dict(mass_error=float("nan")), "mass_error must be a finite number"),
        (dict(speed_gain=[1.0, -2.0]), r"speed_gain must be finite and >= 0"),
    ]:
        with pytest.raises(ValueError, match=message):
            ThresholdModel(**kwargs)


def test_kernel_refuses_samples_out_of_order(arm_plant):
    kernel = MonitorKernel(arm_plant, PAPER_FRICTION, config=MonitorConfig())
    state = kernel.initial_state()
    kernel.update(state, [0.0, 0.001], np.zeros((2, 4)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"t must increase and continue after the last"):
        kernel.update(state, [0.001, 0.002], np.zeros((2, 4)), np.zeros((2, 2)))


@pytest.mark.sim
def test_the_kernels_observer_decides_as_the_observer_block():
    fault = drake_fdi.LossOfEfficiency(1, 0.05, 2.0)
    rule = drake_fdi.IsolatorConfig(horizon=1.0)  # one rule for both monitors
    results = {
        impl: drake_fdi.simulate_arm(
            [fault],
            duration=3.5,
            monitor_config=MonitorConfig(
                implementation=impl, observe=True, observer=ObserverConfig(), isolator=rule
            ),
        )
        for impl in ("sampled", "continuous")
    }
    # the logged r: the kernel's at each 1/256 s instant, held between them as the
    # block's; the same after the onset to 1 ms of timing (the block shows an instant's
    # value one log sample later) and the trapezoid's quadrature noise before it
    r_sampled, r_block = (results[k]["observer_residual"] for k in ("sampled", "continuous"))
    t = results["sampled"].time
    # N m, fault-free (measured 7.4e-4 and 1.1e-5; the threshold is 0.1)
    assert np.abs(r_sampled[t < 2.0]).max() < 1e-3 and np.abs(r_block[t < 2.0]).max() < 2e-5
    instants = np.flatnonzero((np.abs(t * 256 - np.round(t * 256)) < 1e-9) & (t >= 2.1))
    instants = instants[instants + 1 < len(t)]
    np.testing.assert_allclose(r_sampled[instants], r_block[instants + 1], atol=2e-3)
    assert len(np.unique(r_sampled[(t >= 2.5) & (t < 2.75), 1])) == 64  # not held per read
    sampled, block = (results[k].observer_diagnosis for k in ("sampled", "continuous"))
    assert sampled.isolated_faults.keys() == block.isolated_faults.keys() == {"J2-f2"}
    assert sampled.isolated_faults["J2-f2"] == pytest.approx(0.05, rel=1e-3)
    assert sampled.detection_time == pytest.approx(block.detection_time, abs=2e-3)


@pytest.mark.sim
def test_invalid_samples_are_skipped_whatever_the_batches(on_samples, arm_plant):
    t, x, u = log_of(on_samples)
    u = u.copy()
    u[(t >= 1.0) & (t < 1.05)] = np.nan
    kernel = MonitorKernel(arm_plant, PAPER_FRICTION, config=MonitorConfig())
    diagnoses = []
    for size in (16, 100, len(t)):
        state = kernel.initial_state()
        for i in range(0, len(t), size):
            kernel.update(state, t[i : i + size], x[i : i + size], u[i : i + size])
        diagnoses.append(kernel.diagnosis(state))
    for d in diagnoses:
        assert_same_diagnosis(d, diagnoses[0], 1e-12)
        assert d.interruptions == 1 and d.resumed == pytest.approx(1.05, abs=1e-3)
    assert diagnoses[0].isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-3)


def test_sampled_monitor_options_are_checked():
    for kwargs, message in [
        (dict(implementation="fast"), r"implementation must be one of \('sampled', 'continuous'\)"),
        (dict(supplied_energy="exact"), r"supplied_energy must be one of"),
        (dict(sample_period=0.0), r"sample_period must be in \[1e-05, 1\]"),
        (dict(batch_period=-1.0), r"batch_period must be in \(0, 10\]"),
    ]:
        with pytest.raises(ValueError, match=message):
            MonitorConfig(**kwargs).validate()


@pytest.mark.sim
def test_the_observer_band_follows_the_motion():
    observer = ObserverConfig(
        joint_thresholds=[0.3, 0.2], speed_gains=[0.5, 0.0], torque_gains=[0.0, 0.1]
    )
    result = drake_fdi.simulate_arm(
        duration=2.0, monitor_config=MonitorConfig(observe=True, observer=observer)
    )
    t, band = result.time, result["observer_threshold"]
    at = np.flatnonzero(np.abs(t * 256 - np.round(t * 256)) < 1e-9)  # observer instants
    expected = np.array([0.3, 0.2]) + np.abs(result["v"][at]) * [0.5, 0.0]
    expected += np.abs(result["commanded_actuation"][at]) * [0.0, 0.1]  # B = I
    np.testing.assert_allclose(band[at], expected, rtol=1e-12)
    assert band[:, 0].max() > 0.3 + 0.5 * 0.5  # it moved: a band, not a constant
    assert not result.observer_diagnosis.detected
    with pytest.raises(ValueError, match=r"speed_gains and torque_gains .* need the sampled"):
        drake_fdi.build_arm_diagram(
            monitor_config=MonitorConfig(
                implementation="continuous", observe=True, observer=observer
            )
        )


@pytest.mark.sim
def test_the_isolator_sets_aside_the_larger_of_its_noise_floor_and_estimate(on_samples, arm_plant):
    """A floor far above the residual's increments (1e3 J² against ~1e-9) leaves no
    pattern significant: the same samples end *unknown*; a floor of 0 keeps the
    estimate's verdict."""
    t, x, u = log_of(on_samples)
    verdicts = {}
    for floor in (0.0, 1e3):
        config = MonitorConfig(isolator=drake_fdi.IsolatorConfig(noise_floor=floor))
        kernel = MonitorKernel(arm_plant, PAPER_FRICTION, config=config)
        state = kernel.initial_state()
        kernel.update(state, t, x, u)
        verdicts[floor] = kernel.diagnosis(state)
    assert verdicts[0.0].isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-3)
    assert verdicts[1e3].status == Status.UNKNOWN and verdicts[1e3].detected
