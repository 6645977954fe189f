"""A monitor that survives bad data (issue 8): invalid measurements at run time, inputs
that run away, values that are checked and converted, atomic outputs, worker processes."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

import drake_fdi
from drake_fdi import (
    DetectorConfig,
    EnergyBalance,
    EnergyThreshold,
    FaultPatterns,
    MonitorConfig,
    Status,
    isolability,
)
from drake_fdi.arm import PAPER_FRICTION, paper_trajectory, velocity_profile_trajectory
from drake_fdi.cli import main
from drake_fdi.detection import crossing_time
from drake_fdi.energy import invalid_stretches
from drake_fdi.results import SimulationError

ROOT = Path(__file__).resolve().parent.parent


class Corrupt(LeafSystem):
    """Passes a signal through, replacing entries ``index`` by ``value`` on [t1, t2)."""

    def __init__(self, size, t1, t2, value=math.nan, index=None):
        super().__init__()
        self._in = self.DeclareVectorInputPort("in", size)
        self._window, self._value, self._index = (t1, t2), value, index
        self.DeclareVectorOutputPort(
            "out", size, self._calc, prerequisites_of_calc={self._in.ticket(), self.time_ticket()}
        )

    def _calc(self, context, output):
        x = self._in.Eval(context).copy()
        if self._window[0] <= context.get_time() < self._window[1]:
            x[slice(None) if self._index is None else self._index] = self._value
        output.SetFromVector(x)


def run_corrupted(
    target,
    value,
    *,
    index=None,
    window=(1.0, 1.05),
    duration=3.0,
    localization="witness",
    fault_start=2.0,
    implementation="continuous",
):
    """The paper's arm with a 10 N m resistance at ``fault_start``; the monitor's
    ``target`` input ("actuation" or "state") corrupted on ``window``."""
    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    friction = builder.AddSystem(drake_fdi.JointFriction(plant, PAPER_FRICTION))
    pid = builder.AddSystem(PidController(kp=[1e4, 4e3], ki=[1e4, 4e3], kd=[600, 200]))
    source = builder.AddSystem(TrajectorySource(paper_trajectory(), 1))
    injector = builder.AddSystem(
        drake_fdi.FaultInjector(plant, [drake_fdi.IncreasedResistance(0, 10.0, fault_start)])
    )
    state, command = plant.get_state_output_port(), pid.get_output_port_control()
    builder.Connect(state, friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_applied_generalized_force_input_port())
    builder.Connect(state, pid.get_input_port_estimated_state())
    builder.Connect(source.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(command, injector.GetInputPort("commanded_actuation"))
    builder.Connect(state, injector.GetInputPort("state"))
    builder.Connect(injector.GetOutputPort("actuation"), plant.get_actuation_input_port())
    size = 2 if target == "actuation" else 4
    corrupt = builder.AddSystem(Corrupt(size, *window, value=value, index=index))
    builder.Connect(command if target == "actuation" else state, corrupt.get_input_port())
    measured = corrupt.get_output_port()
    monitor = drake_fdi.add_energy_monitor(
        builder,
        plant,
        PAPER_FRICTION,
        state=measured if target == "state" else state,
        commanded_actuation=measured if target == "actuation" else command,
        config=MonitorConfig(
            implementation=implementation, detector=DetectorConfig(localization=localization)
        ),
    )
    logs = {
        name: LogVectorOutput(port, builder, 1 / 1024)
        for name, port in monitor.output_ports().items()
    }
    simulator = Simulator(builder.Build())
    config = drake_fdi.default_simulator_config()
    ApplySimulatorConfig(config, simulator)
    simulator.get_mutable_context().SetAccuracy(config.accuracy)
    plant.SetPositions(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), [-np.pi / 2, 0.0]
    )
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    out = {name: log.FindLog(context).data().T for name, log in logs.items()}
    out["time"] = logs["residual"].FindLog(context).sample_times()
    return monitor.diagnose(context), out


# --- 1-3. invalid measurements at run time -------------------------------------------


@pytest.mark.parametrize(
    "target, value, index, localization",
    [
        ("actuation", math.nan, None, "witness"),
        ("state", math.nan, 0, "sampled"),  # NaN q (Drake's plant would end the process)
        ("state", math.inf, 2, "witness"),  # v = inf (hung the simulation)
        ("state", math.inf, None, "sampled"),
    ],
)
@pytest.mark.sim
def test_invalid_burst_is_flagged_skipped_and_the_later_fault_detected(
    target, value, index, localization
):
    d, out = run_corrupted(target, value, index=index, localization=localization)
    t, valid, r = out["time"], out["valid"][:, 0], out["residual"][:, 0]
    # Flagged from the burst until the first check (every 1/64 s) after a clean interval.
    assert np.all(valid[(t >= 1.0) & (t < 1.05)] == 0) and np.all(np.isnan(r[valid == 0]))
    # (Logs hold the value before the events at a sample time, so the restart at 1.078125 s
    # shows from the next sample.)
    assert t[valid == 0][[0, -1]] == pytest.approx([1.0, 1.078125])
    assert np.all(valid[(t < 1.0) | (t > 1.078125)] == 1)
    # Nothing entered the integrals: the residual is back at zero after the restart ...
    assert np.abs(r[(t >= 1.08) & (t < 2.0)]).max() < 1e-6
    # ... and the fault at 2 s is detected and isolated as without the burst.
    assert 2.0 < d.detection_time < 2.005
    assert d.isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-3)
    assert d.interruptions == 1 and d.invalid_time == pytest.approx(0.05, abs=2e-3)
    assert d.resumed == pytest.approx(1.078125)
    assert "invalid measurements: 1 stretch, 0.05 s, monitoring resumed at 1.0781 s" in d.summary()


@pytest.mark.parametrize(
    "target, value, index",
    [("actuation", math.nan, None), ("state", math.nan, 0), ("state", math.inf, 2)],
)
@pytest.mark.sim
def test_sampled_monitor_skips_an_invalid_burst_and_detects_the_later_fault(target, value, index):
    """The sampled monitor: the samples in [1, 1.05) s are invalid; nothing is integrated
    over an interval that touches one, monitoring restarts at the first valid sample
    (1.05 s) with W continued from its last good value, and the fault at 2 s is found as
    without the burst."""
    d, out = run_corrupted(target, value, index=index, implementation="sampled")
    t, r = out["time"], out["residual"][:, 0]
    assert np.abs(r[(t >= 1.2) & (t < 2.0)]).max() < 1e-6  # nothing entered W
    assert 2.0 < d.detection_time < 2.005
    assert d.isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-3)
    assert d.interruptions == 1 and d.invalid_time == pytest.approx(0.05, abs=2e-3)
    assert d.resumed == pytest.approx(1.05, abs=1e-3)


@pytest.mark.sim
def test_invalid_burst_during_isolation_is_skipped():
    d, _ = run_corrupted("actuation", math.nan, window=(2.5, 2.55), duration=4.5)
    sampled, _ = run_corrupted(
        "actuation", math.nan, window=(2.5, 2.55), duration=4.5, implementation="sampled"
    )
    assert sampled.status == Status.ISOLATED and not sampled.partial
    assert sampled.isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-3)
    assert d.status == Status.ISOLATED and not d.partial
    assert d.isolated_faults == pytest.approx({"J1-f1": 10.0}, rel=1e-3)
    sigma = dict(zip(d.labels, d.correlation, strict=True))
    assert sigma["J1-f1"] > 0.999
    assert d.interruptions == 1


@pytest.mark.sim
def test_offline_pipeline_reports_the_stretch_and_analyses_the_rest(arm_plant):
    r = drake_fdi.simulate_arm([drake_fdi.IncreasedResistance(0, 10.0, 2.0)], duration=3.0)
    x, u = np.hstack([r["q"], r["v"]]), r["commanded_actuation"].copy()
    bad = (r.time >= 1.0) & (r.time < 1.05)
    u[bad] = np.nan
    balance = EnergyBalance(arm_plant, PAPER_FRICTION)
    with pytest.raises(
        ValueError,
        match=r"u must be finite \(and not absurd\); sample 1024 "
        r"\(t = 1.0\) is \[nan nan\]",
    ):
        balance.fault_energy(r.time, x, u)
    assert invalid_stretches(r.time, x, u) == [(1.0, 1.0498046875)]
    w = balance.fault_energy(r.time, x, u, invalid="skip")
    residual = balance.residual(r.time, x, u, window=1.0, invalid="skip")
    assert np.array_equal(np.isnan(w), bad) and np.array_equal(np.isnan(residual), bad)
    assert np.abs(residual[r.time < 2.0][~bad[r.time < 2.0]]).max() < 2e-4
    np.testing.assert_allclose(residual[-1], r["residual"][-1, 0], rtol=1e-4)


def test_bad_states_give_named_errors_not_a_process_exit(arm_plant):
    balance = EnergyBalance(arm_plant, PAPER_FRICTION)
    with pytest.raises(ValueError, match=r"x must be finite \(and not absurd\); sample 0"):
        balance.total_energy([np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"x must have shape \(4,\) or \(N, 4\), got \(3,\)"):
        balance.total_energy(np.zeros(3))
    plant = MultibodyPlant(0.0)
    plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.Finalize()
    with pytest.raises(ValueError, match="FaultInjector: plant has no actuators"):
        drake_fdi.FaultInjector(plant, [])


# --- 4-5. inputs that run away ---------------------------------------------------------


def test_runaway_fault_parameters_are_rejected_up_front():
    with pytest.raises(
        ValueError,
        match=r"frequency must be in \(0, 10000\], got 1e\+300 "
        r"\(beyond a rigid-body model",
    ):
        drake_fdi.Vibration(0, 1.0, 1e300, 0.0, waveform="square")
    with pytest.raises(
        ValueError,
        match=r"vibration frequency 1000 Hz needs integrator steps "
        r"<= 1/\(8 f\) = 0.125 ms, but the simulator's max_step_size is "
        r"0.977 ms",
    ):
        drake_fdi.simulate_arm([drake_fdi.Vibration(0, 1.0, 1e3, 0.0)], duration=0.05)
    with pytest.raises(ValueError, match=r"position must be in \[-1000, 1000\], got 1e\+300"):
        drake_fdi.LockedJoint(0, 0.0, position=1e300)
    with pytest.raises(
        ValueError,
        match=r"magnitude must be in \(0, 1e\+06\], got 1e\+308 "
        r"\(larger values overflow",
    ):
        drake_fdi.IncreasedResistance(0, 1e308, 0.0)
    with pytest.raises(ValueError, match=r"window must span at most 65536 samples"):
        drake_fdi.simulate_arm(duration=0.05, monitor_config=MonitorConfig(window=1e5))


@pytest.mark.sim
def test_stiff_run_stops_fast_with_the_time_and_the_likely_cause():
    start = time.perf_counter()
    with pytest.raises(
        SimulationError,
        match=r"the simulation stopped at t = 1.8\d+e-05 s "
        r"\(Error control wants to select step smaller than minimum allowed "
        r"\(1e-07\)\); likely cause: the active faults \(J1-f1\)",
    ):
        drake_fdi.simulate_arm([drake_fdi.IncreasedResistance(0, 1e6, 0.0)], duration=0.05)
    assert time.perf_counter() - start < 10  # it took 92 s for 0.05 s before


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--fault", "vibration:joint=0:magnitude=1:frequency=1e9:waveform=square"],
            r"frequency must be in \(0, 10000\]",
        ),
        (["--fault", "resistance:joint=0:magnitude=1e6:start=0"], "the simulation stopped at"),
        (["--fault", "locked:joint=0:position=1e300"], r"position must be in \[-1000, 1000\]"),
        (["--fault", "resistance:joint=0:magnitude=1e308"], r"magnitude must be in \(0, 1e\+06\]"),
        (["--window", "1e6"], "window must span at most 65536 samples"),
    ],
)
@pytest.mark.sim
def test_cli_runaways_are_one_line_errors(capsys, tmp_path, argv, message):
    out = tmp_path / "out"
    status = main(["simulate", *argv, "--duration", "0.05", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert __import__("re").search(message, err), err
    assert not any(p for p in out.glob("*") if not p.name.startswith(".")), list(out.glob("*"))


# --- 6-8. values checked and converted --------------------------------------------------


def test_values_are_converted_and_nonsense_is_named():
    fault = drake_fdi.IncreasedResistance(
        np.int64(1), np.float32(2.0), np.float64(1.0), velocity_tolerance=np.float32(0.02)
    )
    assert type(fault.actuator) is int and type(fault.magnitude) is float
    assert type(fault.velocity_tolerance) is float and type(fault.start) is float
    cases = [
        (
            lambda: drake_fdi.IncreasedResistance(0, 1.0, 1.0, velocity_tolerance="0.01"),
            "velocity_tolerance must be a finite number, got '0.01'",
        ),
        (lambda: drake_fdi.IncreasedResistance(0, True, 1.0), "magnitude must be a finite number"),
        (lambda: drake_fdi.IncreasedResistance(True, 1.0, 1.0), "actuator must be a non-negative"),
        (lambda: drake_fdi.CoulombViscousFriction(coulomb="abc"), "coulomb must be numeric"),
        (lambda: drake_fdi.make_fault(["resistance"]), "kind must be one of"),
        (lambda: paper_trajectory([np.nan, 0.0]), r"q0 must be finite"),
        (lambda: velocity_profile_trajectory([[(0, 0), (1, 1)]], [np.inf]), "q0 must be finite"),
        (lambda: crossing_time([], []), "times and margins must be 1-D arrays"),
        (
            lambda: drake_fdi.simulate_arm(duration=0.1, monitor_config={"window": 1.0}),
            "monitor_config: config must be a MonitorConfig, got dict",
        ),
    ]
    for make, message in cases:
        with pytest.raises(ValueError, match=message):
            make()


def run_threshold(plant, duration=0.5, **bounds):
    """An EnergyThreshold fed a moving state [q; v] = [sin t, cos t; cos t, −sin t]."""
    from pydrake.trajectories import PiecewisePolynomial

    t = np.linspace(0.0, duration, 101)
    x = np.stack([np.sin(t), np.cos(t), np.cos(t), -np.sin(t)])
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(t, x)))
    block = builder.AddSystem(EnergyThreshold(plant, window=0.25, **bounds))
    builder.Connect(source.get_output_port(), block.GetInputPort("state"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(duration)


@pytest.mark.sim
def test_negative_bounds_are_caught_on_the_run(arm_plant):
    with pytest.raises(
        ValueError,
        match=r"mass_bound\(q\) must be finite and >= 0 \(eq. 18\), "
        r"got -1.0 at t = 0 s",
    ):
        run_threshold(arm_plant, mass_bound=lambda q: -1.0)
    with pytest.raises(
        ValueError,
        match=r"gravity_bound must be >= 0 \(eq. 18\), but it was "
        r"negative for 0.0\d+ s of the run up to t = 0.0\d+ s",
    ):
        run_threshold(arm_plant, gravity_bound=lambda q: np.sin(q) - 0.5)


def test_isolability_refuses_intervals_it_cannot_judge(arm_plant, nominal_run):
    patterns = FaultPatterns(arm_plant)
    for kwargs, message in [
        (dict(t_start=25.0, t_end=30.0), r"t_start must lie in the log's span \[0, 20\) s"),
        (dict(t_start=10.0, t_end=10.01), r"holds 1 sample\(s\) of sample_period"),
        (dict(t_start=10.0, t_end=12.0, sample_period=-1.0), "sample_period must be > 0"),
        (dict(t_start=10.0, t_end=12.0, sample_period=0.0), "sample_period must be > 0"),
        (dict(t_start=10.0, t_end=12.0, comparison="incremnts"), "comparison must be one of"),
    ]:
        with pytest.raises(ValueError, match=message):
            isolability(nominal_run, patterns, **kwargs)


def test_joint_friction_spares_a_floating_base():
    plant = MultibodyPlant(0.0)
    base = plant.AddRigidBody("base", SpatialInertia.SolidBoxWithMass(2.0, 0.3, 0.3, 0.3))
    link = plant.AddRigidBody("link", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.5))
    plant.AddJoint(RevoluteJoint("hinge", base.body_frame(), link.body_frame(), [0, 0, 1]))
    plant.Finalize()
    assert plant.num_velocities() == 7  # six of the floating base, one of the hinge
    block = drake_fdi.JointFriction(plant, drake_fdi.CoulombViscousFriction(2.0, 3.0))
    context = block.CreateDefaultContext()
    x = np.zeros(plant.num_positions() + 7)
    x[plant.num_positions() :] = 1.0  # every velocity 1
    block.get_input_port().FixValue(context, x)
    force = block.get_output_port().Eval(context)
    hinge = plant.GetJointByName("hinge").velocity_start()
    expected = np.zeros(7)
    expected[hinge] = -(2.0 * np.tanh(100.0) + 3.0)
    np.testing.assert_allclose(force, expected, atol=1e-12)


# --- 9-10. the command line's outputs --------------------------------------------------


@pytest.mark.parametrize("kind", ["empty", "file", "under_file", "dev_null", "unwritable"])
def test_bad_output_folders_are_one_line_errors_before_simulating(capsys, tmp_path, kind):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    out = {
        "empty": "",
        "file": str(a_file),
        "under_file": str(a_file / "sub"),
        "dev_null": "/dev/null",
        "unwritable": "/proc/drake_fdi_out",
    }[kind]
    start = time.perf_counter()
    for command in (["simulate", "--duration", "5"], ["paper"]):
        status = main([*command, "--out", out, "--quiet"])
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith("drake-fdi: error: --out ")
    assert time.perf_counter() - start < 5  # refused before the runs


@pytest.mark.sim
def test_outputs_of_a_run_appear_together_with_a_manifest(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "simulate",
                "--fault",
                "resistance:joint=0:magnitude=10:start=0.5",
                "--duration",
                "1",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    first = json.loads((out / "manifest.json").read_text())
    assert first["files"] == ["isolation.png", "joints.png", "log.npz", "residual.png"]
    # A failing run leaves the folder as it was ...
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert (
        main(
            [
                "simulate",
                "--fault",
                "resistance:joint=0:magnitude=1e6:start=0",
                "--duration",
                "0.05",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 2
    )
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    # ... a complete one replaces the set: no stale isolation.png beside the new log.
    assert main(["simulate", "--duration", "0.5", "--out", str(out), "--quiet"]) == 0
    second = json.loads((out / "manifest.json").read_text())
    assert second["files"] == ["joints.png", "log.npz", "residual.png"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*second["files"], "manifest.json"])
    capsys.readouterr()


# --- 11-12. worker processes -------------------------------------------------------------

_LONG_CASES = (
    "from drake_fdi import Scenario\n"
    "from drake_fdi.runs import simulate_scenarios\n"
    "if __name__ == '__main__':\n"
    "    simulate_scenarios([Scenario(duration=20.0)] * 4, workers=2)\n"
)


def _session_members(sid):
    members = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) == sid:
                    members.append(int(entry))
            except OSError:
                pass
    return members


@pytest.mark.sim
def test_workers_exit_when_their_parent_is_killed(tmp_path):
    script = tmp_path / "campaign.py"
    script.write_text(_LONG_CASES)
    parent = subprocess.Popen(
        [sys.executable, str(script)], start_new_session=True, stderr=subprocess.DEVNULL
    )
    sid = os.getsid(parent.pid)
    deadline = time.time() + 60
    while len(_session_members(sid)) < 4 and time.time() < deadline:  # parent, 2 workers,
        time.sleep(0.2)  # and the resource tracker
    assert len(_session_members(sid)) >= 3
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 15
    while _session_members(sid) and time.time() < deadline:
        time.sleep(0.2)
    assert _session_members(sid) == []


@pytest.mark.sim
def test_missing_main_guard_is_explained(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from drake_fdi import Scenario\n"
        "from drake_fdi.runs import simulate_scenarios\n"
        "simulate_scenarios([Scenario(duration=0.1)] * 2, workers=2)\n"
    )
    result = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode != 0
    # the traceback's last exception line (multiprocessing's resource tracker may warn after it)
    errors = [line for line in result.stderr.splitlines() if line.startswith("RuntimeError")]
    assert errors and 'put the call under `if __name__ == "__main__":`' in errors[-1]
