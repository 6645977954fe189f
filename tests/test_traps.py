"""The traps a new user fell into (issue 7), each reproduced and now closed."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake_fdi
from drake_fdi import DetectorConfig, EnergyResidual, MonitorConfig, Status
from drake_fdi.arm import PAPER_FRICTION
from drake_fdi.paper import PAPER_HORIZON
from robots import UR5_FRICTION, add_ur5, simulate_ur5

# --- 1. a discrete plant ---------------------------------------------------------------


def test_discrete_plant_is_refused_with_the_measured_reason():
    plant = drake_fdi.add_two_link_arm(DiagramBuilder(), time_step=1e-3)
    with pytest.raises(
        ValueError,
        match=r"EnergyResidual: plant is discrete \(time_step = "
        r"0.001 s\).*6.9 J on the paper's 2-link arm.*allow_discrete_plant=True",
    ):
        EnergyResidual(plant, PAPER_FRICTION, window=1.0)
    builder = DiagramBuilder()
    plant = add_ur5(builder, time_step=1e-3)
    with pytest.raises(ValueError, match="plant is discrete"):
        drake_fdi.add_energy_monitor(
            builder,
            plant,
            UR5_FRICTION,
            state=plant.get_state_output_port(),
            commanded_actuation=plant.get_state_output_port(),
        )


@pytest.mark.sim
def test_why_a_discrete_plant_is_refused():
    """Opted in, the UR5's 1 ms time stepping alone raises a false alarm (measured at
    0.29 s, max |r_E| 0.94 J), where the continuous plant stays at ~4e-7 J."""
    config = MonitorConfig(allow_discrete_plant=True, isolate=False)
    discrete = simulate_ur5(duration=2.0, time_step=1e-3, monitor_config=config)
    continuous = simulate_ur5(duration=2.0, monitor_config=config)
    assert discrete.diagnosis.detected and discrete.diagnosis.detection_time < 1.0
    assert np.abs(discrete["residual"]).max() > 0.02
    assert not continuous.diagnosis.detected
    assert np.abs(continuous["residual"]).max() < 1e-5


# --- 2. Drake's default simulator ------------------------------------------------------


def test_witness_detector_without_accuracy_fails_at_initialization_saying_what_to_call():
    handles = drake_fdi.build_arm_diagram(
        [drake_fdi.IncreasedResistance(0, 10.0, 0.5)],
        monitor_config=MonitorConfig(implementation="continuous"),
    )
    simulator = Simulator(handles.diagram)  # Drake's default: RK3 with error control
    with pytest.raises(
        RuntimeError,
        match=r"call simulator.get_mutable_context\(\)."
        r"SetAccuracy\(1e-5\).*or build the detector with "
        r"localization='sampled'",
    ):
        simulator.Initialize()


@pytest.mark.sim
def test_sampled_detector_works_with_drakes_default_simulator():
    config = MonitorConfig(detector=DetectorConfig(localization="sampled"), isolate=False)
    handles = drake_fdi.build_arm_diagram(
        [drake_fdi.IncreasedResistance(0, 10.0, 0.5)], monitor_config=config
    )
    simulator = Simulator(handles.diagram)
    plant_context = handles.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    handles.plant.SetPositions(plant_context, handles.trajectory.value(0.0).ravel())
    simulator.AdvanceTo(1.0)
    t_f = handles.monitor.diagnose(simulator.get_context()).detection_time
    reference = drake_fdi.simulate_arm(
        [drake_fdi.IncreasedResistance(0, 10.0, 0.5)], duration=1.0, monitor_config=config
    )
    assert 0.5 < t_f < 0.7  # the joint starts moving at 0.5 s
    assert t_f == pytest.approx(reference.diagnosis.detection_time, abs=2e-3)


def test_the_harness_monitor_has_no_ports_and_says_which_monitor_has():
    """build_arm_diagram's default monitor is fed from a log: no ports, a clear error."""
    monitor = drake_fdi.build_arm_diagram().monitor
    with pytest.raises(
        ValueError,
        match=r"fed from a log.*no ports.*monitor_block=True.*implementation='continuous'",
    ):
        monitor.output_ports()
    with pytest.raises(ValueError, match=r"fed from a log"):
        monitor.port("residual")
    block = drake_fdi.build_arm_diagram(monitor_block=True).monitor
    assert block.port("residual").get_name() == "residual"
    assert "observer_residual" not in block.output_ports()


# --- 3. defaults that suit a generic run; partial diagnoses ------------------------------


@pytest.mark.sim
def test_default_horizon_finishes_a_short_run_and_the_paper_passes_its_own():
    r = drake_fdi.simulate_arm([drake_fdi.LossOfEfficiency(0, 0.2, 5.0)], duration=10.0)
    d = r.diagnosis
    assert d.status == Status.ISOLATED and not d.partial and d.horizon == 2.0
    assert d.isolated_faults == pytest.approx({"J1-f2": 0.2}, rel=1e-3)
    assert r["status"][-1, 0] == Status.ISOLATED  # the block's own output, not "isolating"
    assert PAPER_HORIZON == 9.5 and drake_fdi.IsolatorConfig().horizon == 2.0


@pytest.mark.sim
def test_run_ending_inside_the_horizon_reports_a_partial_diagnosis():
    r = drake_fdi.simulate_arm([drake_fdi.LossOfEfficiency(0, 0.2, 5.0)], duration=6.0)
    d = r.diagnosis
    assert r["status"][-1, 0] == Status.ISOLATING  # the block is still isolating ...
    assert d.partial and d.status == Status.ISOLATED  # ... the diagnosis says what it saw
    assert 0.9 < d.seen < 1.0 and d.isolated_faults == pytest.approx({"J1-f2": 0.2}, rel=1e-3)
    # seen: from t_F to the last sample (the run's end)
    assert d.seen == pytest.approx(6.0 - d.detection_time, abs=1e-9)
    assert d.summary().endswith("[partial: the run ended 0.996 s into the 2 s isolation horizon]")


# --- 4. unknown faults come with the monitor's best fit --------------------------------


@pytest.mark.sim
def test_unknown_fault_reports_best_fit_and_fit_quality():
    r = drake_fdi.simulate_arm([drake_fdi.Vibration(0, 3.0, 2.0, 1.0)], duration=3.5)
    d = r.diagnosis
    assert d.status == Status.UNKNOWN and not d.isolated_faults
    assert 0.0 < d.fit_quality < 0.9  # below fit_threshold: why it is unknown
    np.testing.assert_allclose(r["fit_quality"][-1, 0], d.fit_quality)
    assert d.best_fit_faults and all(k > 0 for k in d.best_fit_faults.values())
    assert f"R² = {d.fit_quality:.3f}" in d.summary() and "best fit: J" in d.summary()


@pytest.fixture(scope="module")
def ur5_efficiency_runs():
    fault = drake_fdi.LossOfEfficiency(1, 0.3, 3.0)
    exact = simulate_ur5([fault])
    wrong = simulate_ur5([fault], model_mass_error=0.05, model_friction_error=0.2)
    return exact, wrong


def test_ur5_labels_use_the_plants_names(ur5_efficiency_runs):
    exact, _ = ur5_efficiency_runs
    assert exact.metadata["actuator_names"][:2] == ["shoulder_pan_joint", "shoulder_lift_joint"]
    assert exact.pattern_labels[:3] == [
        "shoulder_pan_joint-f1",
        "shoulder_pan_joint-f2",
        "shoulder_lift_joint-f1",
    ]
    assert exact.metadata["faults"][0]["label"] == "shoulder_lift_joint-f2"
    d = exact.diagnosis
    assert d.status == Status.ISOLATED
    assert d.isolated_faults == pytest.approx({"shoulder_lift_joint-f2": 0.3}, rel=1e-3)
    assert "shoulder_lift_joint: loss of efficiency" in d.summary()


def test_ur5_with_model_error_shows_what_the_monitor_thinks(ur5_efficiency_runs):
    """With masses 5 % and friction 20 % off, the true pattern still correlates best
    (σ = 0.999) and leads the best fit, but the model error in the residual biases the
    magnitude (measured 0.24 for 0.3 by least squares; 0.05 by the paper's ratio of sums):
    the case for identifying the model."""
    _, wrong = ur5_efficiency_runs
    d = wrong.diagnosis
    sigma = dict(zip(d.labels, d.correlation, strict=True))
    assert (
        max(sigma, key=sigma.get) == "shoulder_lift_joint-f2"
        and sigma["shoulder_lift_joint-f2"] > 0.99
    )
    best = d.best_fit_faults
    assert max(best, key=best.get) == "shoulder_lift_joint-f2"
    assert 0.6 * 0.3 < d.isolated_faults["shoulder_lift_joint-f2"] < 0.9 * 0.3


# --- 6. figures --------------------------------------------------------------------------


@pytest.mark.sim
def test_residual_figure_shows_the_band_and_labels_its_events():
    from drake_fdi.plotting import plot_joints, plot_residual

    r = drake_fdi.simulate_arm([drake_fdi.IncreasedResistance(0, 10.0, 1.0)], duration=2.0)
    fig = plot_residual(r)
    zoom = fig.axes[2]
    th = r["threshold"][0, 0]
    assert zoom.get_ylim() == pytest.approx((-4 * th, 4 * th))  # the band at full height
    lo, hi = zoom.get_xlim()
    assert lo < 1.0 < r.diagnosis.detection_time < hi < 1.3
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert "fault onset" in legend and any(s.startswith("detected at 1.00") for s in legend)
    joints = [t.get_text() for t in plot_joints(r).axes[0].get_legend().get_texts()]
    assert joints[:2] == ["J1 reference", "J1"] and "fault onset" in joints


# --- 7. a skipped test says why ----------------------------------------------------------


@pytest.mark.sim
def test_skipped_panda_test_prints_its_reason(tmp_path):
    env = {"DRAKE_FDI_PANDA_DATA": str(tmp_path / "nowhere"), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/test_panda.py", "-p", "no:cacheprovider"],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(__import__("pathlib").Path(__file__).resolve().parent.parent),
    ).stdout
    lines = [line for line in out.splitlines() if line.startswith("SKIPPED")]
    assert len(lines) == 1 and f"no Panda data at {tmp_path / 'nowhere'}" in lines[0], out
