"""Sensing, Scenario in YAML, campaigns on Dask with resume, and the metrics (issue 10)."""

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
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

import drake_fdi
from drake_fdi.campaign import (
    EXAMPLE_CONFIG,
    CampaignConfig,
    loads_campaign,
    run_campaign,
    run_spec,
    simulate_run,
)
from drake_fdi.campaign.folder import _check_same_campaign
from drake_fdi.metrics import compute_metrics, confusion_label, method_view, roc_curve
from drake_fdi.scenario import Scenario, dump_scenario, loads_scenario, simulate_scenario
from drake_fdi.sensing import SensingConfig, add_sensing

ROOT = Path(__file__).resolve().parent.parent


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


@pytest.mark.sim
def test_same_seed_same_run_other_seed_other_run():
    sensing = SensingConfig(position_noise=1e-4, torque_noise=0.5)
    runs = [
        drake_fdi.simulate_arm(duration=0.5, sensing=sensing, seed=s, monitor=False)
        for s in (7, 7, 8)
    ]
    assert np.array_equal(runs[0]["q_measured"], runs[1]["q_measured"])
    assert np.array_equal(runs[0]["actuation_measured"], runs[1]["actuation_measured"])
    assert not np.array_equal(runs[0]["q_measured"], runs[2]["q_measured"])


@pytest.mark.sim
def test_yaml_round_trip_gives_the_identical_run():
    scenario = Scenario(
        duration=1.5,
        seed=11,
        sensing=SensingConfig(torque_noise=0.3),
        faults=[drake_fdi.LossOfEfficiency(1, 0.3, 0.8)],
    )
    text = dump_scenario(scenario)
    assert "!LossOfEfficiency" in text and "seed: 11" in text
    again = loads_scenario(text)
    assert dump_scenario(again) == text
    first, second = simulate_scenario(scenario), simulate_scenario(again)
    for name in first.names:
        assert np.array_equal(first[name], second[name], equal_nan=True), name
    with pytest.raises(ValueError, match="The fields \\['nonsense'\\] were unknown"):
        loads_scenario("nonsense: 1\n")
    with pytest.raises(ValueError, match=r"position_noise must be in \[0, 1\]"):
        loads_scenario("sensing: {position_noise: 5.0}\n")


@pytest.mark.sim
def test_runs_are_reproducible_across_processes():
    config = loads_campaign(
        EXAMPLE_CONFIG.replace("duration: 20.0", "duration: 1.0").replace(
            "onset: [5.0, 15.0]", "onset: [0.2, 0.6]"
        )
    )
    text = EXAMPLE_CONFIG.replace("duration: 20.0", "duration: 1.0").replace(
        "onset: [5.0, 15.0]", "onset: [0.2, 0.6]"
    )
    here = simulate_run(text, 3)
    code = (
        "import json, sys\nfrom drake_fdi.campaign import simulate_run\n"
        "print(json.dumps(simulate_run(sys.stdin.read(), 3)))"
    )
    there = json.loads(
        subprocess.run(
            [sys.executable, "-c", code], input=text, text=True, capture_output=True, check=True
        ).stdout
    )
    assert here["status"] == there["status"] == "ok"
    assert here["residual"] == there["residual"] and here["seed"] == there["seed"]
    assert run_spec(config, 3).seed == here["seed"] != run_spec(config, 4).seed


# --- metrics on records with known answers --------------------------------------------


def record(
    fault=None, detection=None, isolated=(), magnitude=None, residual_peak=0.0, status="isolated"
):
    labels = ["J1-f1", "J1-f2", "J2-f1", "J2-f2"]
    t = np.arange(0.0, 20.0, 0.25)
    r = np.zeros_like(t)
    if fault is None:
        r[40] = residual_peak
    else:
        r[t >= fault["start"]] = residual_peak
    return {
        "status": "ok",
        "duration": 20.0,
        "fault": fault,
        "diagnosis": {
            "detection_time": detection,
            "labels": labels,
            "isolated": [lab in isolated for lab in labels],
            "magnitude": [magnitude if lab in isolated else 0.0 for lab in labels],
            "status": status,
        },
        "residual_time": t.tolist(),
        "residual": r.tolist(),
        "threshold": [1.0] * len(t),
    }


def fault(label, start, magnitude):
    return {
        "kind": "efficiency",
        "actuator": int(label[1]) - 1,
        "start": start,
        "magnitude": magnitude,
        "label": label,
    }


def test_metrics_on_synthetic_records():
    records = [
        record(residual_peak=0.5),  # nominal, quiet
        record(residual_peak=2.0, detection=10.0, isolated=()),  # nominal false alarm
        record(residual_peak=0.2),
        record(residual_peak=0.3),
        record(fault("J1-f2", 5.0, 0.05), 5.1, ("J1-f2",), 0.06, residual_peak=3.0),
        record(fault("J2-f2", 8.0, 0.05), 8.5, ("J1-f2",), 0.05, residual_peak=1.5),
        record(fault("J2-f2", 8.0, 0.05), 10.0, ("J2-f2",), 0.04, residual_peak=1.2),  # late
        record(fault("J2-f2", 8.0, 0.05), None, residual_peak=0.4),  # missed
        {"status": "failed", "error": "RuntimeError: boom", "index": 9},
    ]
    m = compute_metrics(records, deadline=1.0)
    assert (m["runs"], m["failed"], m["nominal_runs"], m["faulty_runs"]) == (9, 1, 4, 4)
    assert m["false_alarm_rate"] == 0.25
    hours = (4 * 20.0 + 5.0 + 8.0 * 3) / 3600
    assert m["false_alarms_per_hour"] == pytest.approx(1 / hours)
    assert m["detection_rate"] == 0.5  # two of four within 1 s
    assert m["delays"] == pytest.approx([0.1, 0.5, 2.0])
    assert m["delay_median"] == pytest.approx(0.5)
    assert m["delay_p95"] == pytest.approx(np.quantile([0.1, 0.5, 2.0], 0.95))
    assert m["isolation_accuracy"] == pytest.approx(2 / 3)
    assert m["confusion"] == {
        "J1-f2": {"J1-f2": 1},
        "J2-f2": {"J1-f2": 1, "J2-f2": 1, "not detected": 1},
    }
    assert m["identification_error"]["median"] == pytest.approx(0.2)  # |0.06 - 0.05|/0.05, 0.2
    by_actuator = m["detection_by"]["actuator"]
    assert by_actuator["0"] == {"runs": 1, "detection_rate": 1.0, "missed_detection_rate": 0.0}
    assert by_actuator["1"]["runs"] == 3
    assert by_actuator["1"]["detection_rate"] == pytest.approx(1 / 3)
    roc = roc_curve(records, deadline=1.0, thresholds=[0.1, 1.0, 2.5])
    assert roc["false_alarm_rate"] == [1.0, 0.25, 0.0]
    assert roc["detection_rate"] == [1.0, 0.75, 0.25]
    assert m["errors"] == [{"index": 9, "error": "RuntimeError: boom"}]
    assert confusion_label(record(fault("J1-f1", 5.0, 1.0), 4.0)) == "false alarm"


def test_observer_metrics_read_the_observer_keys():
    energy = record(fault("J1-f2", 5.0, 0.05), 5.1, ("J1-f2",), 0.05, residual_peak=3.0)
    observed = dict(
        energy,
        observer_diagnosis=dict(
            energy["diagnosis"], detection_time=5.02, isolated=[False, False, True, False]
        ),
        observer_residual=[0.0] * 20 + [2.0] * 60,
    )
    nominal = dict(
        record(residual_peak=0.5),
        observer_diagnosis={"detection_time": None},
        observer_residual=[0.5] * 80,
    )
    m = compute_metrics([observed, nominal], method="observer")
    assert m["delays"] == pytest.approx([0.02])
    assert m["confusion"] == {"J1-f2": {"J2-f1": 1}} and m["isolation_accuracy"] == 0.0
    roc = roc_curve(method_view([observed, nominal], "observer"), thresholds=[0.4, 1.0, 3.0])
    assert roc["false_alarm_rate"] == [1.0, 0.0, 0.0]
    assert roc["detection_rate"] == [1.0, 1.0, 0.0]
    assert compute_metrics([observed, nominal])["confusion"] == {"J1-f2": {"J1-f2": 1}}
    both = compute_metrics([observed, nominal], method="combined")
    assert both["delays"] == pytest.approx([0.02])  # the first alarm
    assert both["confusion"] == {"J1-f2": {"J2-f1": 1}}  # the observer's isolation
    assert both["false_alarm_rate"] == 0.0
    # only the observer alarms, without isolating: the run is detected, its fault unknown
    quiet = record(fault("J2-f2", 5.0, 0.05), None, (), status="no fault")
    alone = dict(
        quiet,
        observer_diagnosis=dict(quiet["diagnosis"], detection_time=5.3, status="unknown"),
        observer_residual=[0.0] * 20 + [2.0] * 60,
    )
    lone = compute_metrics([alone, nominal], method="combined")
    assert lone["detection_rate"] == 1.0 and lone["delays"] == pytest.approx([0.3])
    assert lone["confusion"] == {"J2-f2": {"unknown": 1}}
    with pytest.raises(ValueError, match="record None has no 'observer_diagnosis'"):
        compute_metrics([energy], method="observer")
    with pytest.raises(ValueError, match="method must be one of"):
        compute_metrics([energy], method="kalman")


# --- campaigns on Dask -----------------------------------------------------------------

SHORT = """\
runs: {runs}
nominal_share: 0.5
faults: {{efficiency: [0.3, 0.3]}}
onset: [0.3, 0.5]
seed: 4
base:
  duration: 1.0
  monitor: {{floor: 0.05, isolator: {{horizon: 0.5}}}}
"""


@pytest.mark.sim
def test_dask_campaign_of_short_runs_records_failures_and_metrics(tmp_path):
    pytest.importorskip("dask.distributed")
    text = SHORT.format(runs=4)
    config = loads_campaign(text)
    m = run_campaign(config, tmp_path / "camp", workers=1, progress=False, config_text=text)
    assert m["runs"] == 4 and m["failed"] == 0
    for name in ("metrics.json", "metrics.md", "roc.png", "delays.png", "confusion.png"):
        assert (tmp_path / "camp" / name).stat().st_size > 100
    faulty = [
        r
        for r in (
            json.loads(p.read_text())
            for p in sorted((tmp_path / "camp" / "runs").glob("run-*.json"))
        )
        if r["fault"]
    ]
    assert faulty and all(confusion_label(r) == r["fault"]["label"] for r in faulty)
    # Resuming into it: more runs extend the campaign, another campaign is refused whole.
    _check_same_campaign(tmp_path / "camp" / "campaign.yaml", loads_campaign(SHORT.format(runs=9)))
    other = SHORT.format(runs=4).replace("floor: 0.05", "floor: 0.07")
    before = (tmp_path / "camp" / "campaign.yaml").read_text()
    with pytest.raises(
        ValueError,
        match=r"camp: its runs/ belong to another campaign \(its "
        r"campaign.yaml differs in more than runs\); use a new --out",
    ):
        run_campaign(loads_campaign(other), tmp_path / "camp", workers=1, progress=False)
    assert (tmp_path / "camp" / "campaign.yaml").read_text() == before
    failing = (
        SHORT.format(runs=2)
        .replace("{efficiency: [0.3, 0.3]}", "{vibration: [1.0, 1.0]}")
        .replace("nominal_share: 0.5", "nominal_share: 0.0")
    )
    failing += "vibration_frequency: 1000.0\n"
    m = run_campaign(
        loads_campaign(failing), tmp_path / "fail", workers=1, progress=False, config_text=failing
    )
    assert m["failed"] == 2 and "vibration frequency 1000 Hz" in m["errors"][0]["error"]


@pytest.mark.sim
def test_campaign_resumes_after_kill_9(tmp_path):
    pytest.importorskip("dask.distributed")
    config = tmp_path / "campaign.yaml"
    config.write_text(
        SHORT.format(runs=20)
        .replace("duration: 1.0", "duration: 0.6")
        .replace("onset: [0.3, 0.5]", "onset: [0.2, 0.3]")
    )
    out = tmp_path / "out"
    argv = [
        sys.executable,
        "-m",
        "drake_fdi.cli",
        "campaign",
        str(config),
        "--out",
        str(out),
        "--workers",
        "2",
        "--quiet",
    ]
    first = subprocess.Popen(
        argv, start_new_session=True, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "runs").glob("run-*.json"))) < 4:
        time.sleep(0.2)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    partial = len(list((out / "runs").glob("run-*.json")))
    assert 4 <= partial < 20
    result = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    files = sorted((out / "runs").glob("run-*.json"))
    records = [json.loads(p.read_text()) for p in files]  # every one parses
    assert [r["index"] for r in records] == list(range(20))  # all there, none twice
    assert json.loads((out / "metrics.json").read_text())["runs"] == 20


def test_campaign_config_is_checked(tmp_path):
    for scheduler in (5, "", True):
        with pytest.raises(ValueError, match=r"scheduler must be a Dask scheduler's address"):
            run_campaign(loads_campaign(SHORT.format(runs=1)), tmp_path, scheduler=scheduler)
    with pytest.raises(ValueError, match=r"workers must be an integer >= 1, got 0"):
        run_campaign(loads_campaign(SHORT.format(runs=1)), tmp_path, workers=0)
    assert not list(tmp_path.iterdir())  # refused before anything is written
    from drake_fdi.campaign import load_campaign
    from drake_fdi.scenario import load_scenario

    for load, what in ((load_campaign, "campaign"), (load_scenario, "scenario")):
        with pytest.raises(ValueError, match=rf"cannot read the {what} '.*nothing.yaml': No such"):
            load(tmp_path / "nothing.yaml")
    with pytest.raises(ValueError, match=r"^scenario: .*durations"):
        loads_scenario("durations: 3\n")
    with pytest.raises(ValueError, match=r"onset must end before the base scenario's duration"):
        loads_campaign("onset: [5.0, 30.0]\n")
    with pytest.raises(ValueError, match=r"faults must map some of"):
        loads_campaign("faults: {jam: [1.0, 2.0]}\n")
    assert isinstance(loads_campaign(EXAMPLE_CONFIG), CampaignConfig)
    assert math.isclose(loads_campaign(EXAMPLE_CONFIG).base.sensing.position_noise, 1e-5)
