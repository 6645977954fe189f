"""A campaign's commissioning (issue 16): the monitor's model identified and its
thresholds calibrated on nominal runs, once before the runs, saved beside them, reused on
resume; and a campaign on a robot other than the paper's arm."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
from campaign_fakes import SHORT, inline

import drake_fdi.campaign.commission as commission_module
from drake_fdi.calibration import calibrate_threshold_on_runs
from drake_fdi.campaign import RunRecord, load_campaign, loads_campaign, run_campaign
from drake_fdi.campaign.commission import nominal_scenario
from drake_fdi.campaign.config import campaign_identity
from drake_fdi.campaign.worker import simulate_run
from drake_fdi.energy import EnergyBalance
from drake_fdi.model import EnergyModel
from drake_fdi.scenario import loads_scenario, scenario_diagram, simulate_scenario
from robots import UR5_URDF, find_robot_file

SENSING = (
    "{rate: 1000.0, ticks_per_revolution: 262144, position_noise: 1.0e-05, "
    "torque_noise: 0.5, controller_cutoff: 100.0, monitor_cutoff: 10.0}"
)

ARM = """\
runs: RUNS
nominal_share: 0.5
faults: {efficiency: [0.1, 0.1]}
onset: [3.0, 4.0]
seed: 3
commissioning:
  prior_mass_error: 0.05
  prior_friction_error: 0.2
  identification: {seed: 101, duration: 10.0}
  calibration: {seed: 300, duration: 8.0}
base:
  duration: 6.0
  sensing: SENSING
  monitor: {isolator: {horizon: 1.0}, observe: true}
"""


def arm(runs: int) -> str:
    return ARM.replace("RUNS", str(runs)).replace("SENSING", SENSING)


def records(folder):
    return [RunRecord.from_json(p.read_text()) for p in sorted((folder / "runs").glob("*.json"))]


def in_process(monkeypatch):
    """The campaign's runs simulated in the test's process (no pool to start)."""
    return inline(monkeypatch, run=simulate_run)


@pytest.mark.sim
def test_commissioning_identifies_calibrates_and_the_runs_use_it(tmp_path, monkeypatch):
    in_process(monkeypatch)
    config = loads_campaign(arm(2))
    out = tmp_path / "camp"
    run_campaign(config, out, progress=False)
    where = out / "commissioning"
    assert {p.name for p in where.iterdir()} == {
        "model.json",
        "calibration.json",
        "commissioning.json",
        "identification.png",
        "calibration.png",
    }
    record = json.loads((where / "commissioning.json").read_text())
    identification = record["identification"]
    # from what a robot logs (the measured signals), the model explains the held-out
    # windows ~25x better than the prior it started from (masses 5 %, friction 20 % off)
    assert identification["signals"] == record["calibration"]["signals"] == "measured"
    assert identification["heldout"]["std"] < 0.1 * identification["prior"]["std"]
    # the floor is set for 1 % false alarms per run from the tail of the three
    # calibration runs' window maxima (seeds 300, 301, 302) under that model: recomputed
    assert record["calibration"]["seeds"] == [300, 301, 302]
    largest, logs = [], []
    for seed in (300, 301, 302):
        run = dataclasses.replace(config.commissioning.calibration, seed=seed)
        calibration = nominal_scenario(config, run)
        assert calibration.seed == seed and calibration.duration == 8.0
        assert not calibration.monitored and not calibration.faults
        plant = scenario_diagram(calibration).plant
        model = EnergyModel.load(where / "model.json", plant)
        t, x, u = simulate_scenario(calibration).monitor_log()
        logs.append((t, x, u))
        largest.append(np.abs(EnergyBalance(plant, model).residual(t, x, u, window=1.0)).max())
    assert record["calibration"]["max_residual_by_run"] == pytest.approx(largest, rel=1e-9)
    tail = calibrate_threshold_on_runs(plant, logs, model=model, false_alarm_rate=0.01)
    assert record["floor"] == pytest.approx(tail.floor, rel=1e-9) and tail.runs == 3
    assert record["floor"] >= max(largest)
    assert record["false_alarm_rate"] == 0.01 and record["margin"] is None
    assert 0 < record["predicted_rate"] <= 0.01 + 1e-12
    assert record["degrees_of_freedom"] == 16  # 8 windows a run x (3 - 1)
    low, high = record["predicted_rate_interval"]
    assert low < record["predicted_rate"] < high
    # one run's largest residual is one draw of it: the runs differ
    assert max(largest) > 1.05 * min(largest)
    assert 0.01 < record["floor"] < 0.5  # J: 0.131 measured; the exact model's noise floor
    assert len(record["observer_thresholds"]) == 2
    assert 0.0 < record["isolator_noise_floor"] < 1e-2  # J² per 1/128 s increment
    # every run's monitor is the commissioned one: its scenario carries model and bands
    identity = campaign_identity(config)
    for run in records(out):
        scenario = loads_scenario(run.scenario)
        assert run.ok and run.campaign == identity
        assert scenario.monitor.floor == record["floor"]
        assert scenario.monitor.observer.joint_thresholds == record["observer_thresholds"]
        assert json.loads(scenario.model.identified_data) == json.loads(
            (where / "model.json").read_text()
        )
        assert scenario.model.mass_error == scenario.model.friction_error == 0.0
        assert scenario.monitor.isolator.noise_floor == record["isolator_noise_floor"]


@pytest.mark.sim
def test_a_resumed_campaign_reads_its_commissioning_back(tmp_path, monkeypatch, capsys):
    in_process(monkeypatch)
    out = tmp_path / "camp"
    run_campaign(loads_campaign(arm(1)), out, progress=False)
    first = (out / "commissioning" / "commissioning.json").read_text()

    def again(*args, **kwargs):
        raise AssertionError("commissioned twice")

    monkeypatch.setattr(commission_module, "_commission", again)
    run_campaign(loads_campaign(arm(2)), out, progress=False)
    assert (out / "commissioning" / "commissioning.json").read_text() == first
    assert "commissioning read back from" in capsys.readouterr().err
    assert [r.index for r in records(out)] == [0, 1]


def test_commissioning_fields_are_checked():
    def refused(text):
        with pytest.raises(ValueError) as e:
            loads_campaign(text)
        return str(e.value)

    base = arm(1)
    assert refused(
        base.replace("prior_mass_error:", "calibration_runs: 0\n  prior_mass_error:")
    ) == ("campaign: commissioning.calibration_runs must be an integer in [1, 100], got 0")
    assert refused(base.replace("prior_mass_error: 0.05", "prior_mass_error: 1.0")) == (
        "campaign: commissioning.prior_mass_error must be in (-1, 1), got 1.0"
    )
    wide = base.replace("prior_friction_error: 0.2", "prior_friction_error: 0.2\n  bands: wide")
    assert refused(wide) == (
        "campaign: commissioning.bands must be one of ('constant', 'motion'), got 'wide'"
    )
    assert refused(base.replace("seed: 300", "seed: -3")) == (
        "campaign: commissioning.calibration.seed must be an integer in [0, 2**32), got -3"
    )
    assert refused(base.replace("margin", "") + "mass_error: [-0.05, 0.05]\n") == (
        "campaign: mass_error must be [0, 0] with commissioning (the monitor's model is the "
        "commissioned one: no error is drawn per run), got [-0.05, 0.05]"
    )
    assert refused(base.replace("prior_friction_error: 0.2", "prior_friction: 0.2")) == (
        "campaign: commissioning: unknown field(s) ['prior_friction']; expected some of "
        "['balances', 'bands', 'calibration', 'calibration_runs', 'false_alarm_rate', "
        "'identification', 'identify', 'margin', 'prior_friction_error', 'prior_mass_error']"
    )
    assert refused(
        base.replace("prior_mass_error:", "false_alarm_rate: 0.9\n  prior_mass_error:")
    ) == ("campaign: commissioning.false_alarm_rate must be in (0, 0.5], got 0.9")
    assert refused(
        base.replace("prior_mass_error:", "balances: [momentum]\n  prior_mass_error:")
    ) == (
        "campaign: commissioning.balances must be [energy] or [energy, momentum], got ['momentum']"
    )


UR5_HOME = "{shoulder_lift_joint: -1.2, elbow_joint: 1.4, wrist_1_joint: -1.6}"
UR5 = f"""\
runs: 2
nominal_share: 0.5
faults: {{efficiency: [0.2, 0.2]}}
actuators: [1]
onset: [2.0, 2.5]
seed: 1
commissioning:
  prior_mass_error: 0.05
  prior_friction_error: 0.2
  identification: {{seed: 101, duration: 8.0}}
  calibration: {{seed: 300}}
base:
  duration: 4.0
  robot: {{model: ur5.urdf, q0: {UR5_HOME}}}
  trajectory: !Waypoints
    times: [0.0, 2.0, 4.0]
    positions: [[0.0, -1.2, 1.4, -1.6, -1.5, 0.0], [0.5, -0.8, 1.0, -1.2, -1.1, 0.6],
                [0.0, -1.2, 1.4, -1.6, -1.5, 0.0]]
  controller: !InverseDynamicsGains {{kp: [400.0], kd: [40.0]}}
  friction: {{coulomb: [1.0], viscous: [0.5]}}
  sensing: {SENSING.replace("torque_noise: 0.5", "torque_noise: 0.1")}
  monitor: {{isolator: {{horizon: 1.0}}}}
"""


@pytest.mark.sim
def test_a_campaign_on_a_ur5_is_commissioned_and_names_its_joints(tmp_path, monkeypatch):
    in_process(monkeypatch)
    shutil.copy(find_robot_file(UR5_URDF), tmp_path / "ur5.urdf")
    (tmp_path / "ur5.yaml").write_text(UR5)
    config = load_campaign(tmp_path / "ur5.yaml")  # the URDF read from the YAML's folder
    metrics = run_campaign(config, tmp_path / "camp", progress=False)
    runs = {r.fault is None: r for r in records(tmp_path / "camp")}
    nominal, faulty = runs[True], runs[False]
    assert not nominal.diagnosis.detected  # the calibrated floor holds on a fault-free run
    assert faulty.fault.label == "shoulder_lift_joint-f2"
    assert 2.0 < faulty.diagnosis.detection_time < 2.5 + 1.0
    assert metrics["false_alarm_rate"] == 0.0 and metrics["detection_rate"] == 1.0
    assert list(metrics["detection_by"]["actuator"]) == ["1 (shoulder_lift_joint)"]
    model = json.loads((tmp_path / "camp" / "commissioning" / "model.json").read_text())
    assert "shoulder_link" in model["bodies"]


@pytest.mark.sim
def test_commissioned_bands_that_follow_the_motion_reach_the_runs(tmp_path, monkeypatch):
    in_process(monkeypatch)
    text = arm(1).replace("prior_friction_error: 0.2", "prior_friction_error: 0.2\n  bands: motion")
    run_campaign(loads_campaign(text), tmp_path, progress=False)
    record = json.loads((tmp_path / "commissioning" / "commissioning.json").read_text())
    assert record["bands"] == "motion" and len(record["speed_gains"]) == 2
    assert len(record["observer_speed_gains"]) == len(record["observer_torque_gains"]) == 2
    assert any(record["observer_speed_gains"] + record["observer_torque_gains"])
    (run,) = records(tmp_path)
    monitor = loads_scenario(run.scenario).monitor
    assert monitor.speed_gains == record["speed_gains"]
    assert monitor.observer.speed_gains == record["observer_speed_gains"]
    assert monitor.observer.torque_gains == record["observer_torque_gains"]
    onset = run.fault.start if run.fault else run.duration
    before = np.asarray(run.residual_time) < onset
    assert run.ok and np.nanmax(np.asarray(run.observer_margin)[before]) < 1.0  # inside


def fake_commissioning(monkeypatch):
    """Commissioning without simulating: the exact model saved as if identified, a floor
    and a calibration file, as _commission writes them."""
    from drake_fdi.robot import RobotConfig, robot_plant

    def fake(config, where, *, say):
        where.mkdir(parents=True, exist_ok=True)
        record = {"identified": config.commissioning.identify, "floor": 0.05}
        text = ""
        if config.commissioning.identify:
            plant = robot_plant(RobotConfig())
            EnergyModel.prior(plant, config.base.friction.model(2)).save(where / "model.json")
            text = (where / "model.json").read_text()
        (where / "calibration.json").write_text('{"floor": 0.05}\n')
        (where / "commissioning.json").write_text(json.dumps(record) + "\n")
        return record, text

    monkeypatch.setattr(commission_module, "_commission", fake)


def fast(runs: int) -> str:
    """A short campaign on the arm, commissioned (by :func:`fake_commissioning`)."""
    return SHORT.format(runs=runs) + "commissioning: {identify: true}\n"


def test_a_commissioning_edited_since_the_runs_is_refused_naming_the_file(tmp_path, monkeypatch):
    inline(monkeypatch)  # fake runs: the orchestration only
    fake_commissioning(monkeypatch)
    out = tmp_path / "camp"
    run_campaign(loads_campaign(fast(2)), out, progress=False)
    where = out / "commissioning"
    made = records(out)
    assert all(r.commissioning == commission_module.commissioning_digests(where) for r in made)
    assert set(made[0].commissioning) == {"commissioning.json", "model.json", "calibration.json"}
    path = where / "commissioning.json"
    good = path.read_text()
    # the case: identified turned false, so that new runs would use the URDF's model
    path.write_text(good.replace('"identified": true', '"identified": false'))
    with pytest.raises(ValueError) as e:
        run_campaign(loads_campaign(fast(3)), out, progress=False)
    assert str(e.value) == (
        f"{str(path)!r}: identified is false, but the campaign's commissioning.identify is "
        f"true (was the file edited?); remove {str(where)!r} to commission again"
    )
    path.write_text(good.replace("0.05", "0.07"))  # a floor the runs did not use
    with pytest.raises(ValueError) as e:
        run_campaign(loads_campaign(fast(3)), out, progress=False)
    assert str(e.value) == (
        f"--out {str(out)!r}: commissioning/commissioning.json differs from the one run(s) 0, 1 "
        "were made with (their records carry its digest): restore it, or remove commissioning/ "
        "and runs/ to start over"
    )
    model = where / "model.json"
    intact = model.read_text()
    path.write_text(good)
    model.write_text(intact + " ")  # the same model, other bytes: still not the runs' file
    with pytest.raises(ValueError, match=r"commissioning/model.json differs from the one run"):
        run_campaign(loads_campaign(fast(3)), out, progress=False)
    model.write_text(intact)
    run_campaign(loads_campaign(fast(3)), out, progress=False)
    assert [r.index for r in records(out)] == [0, 1, 2]  # restored: the campaign resumes


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda r: {**r, "floor": "0.05"},
            "floor must be a finite number > 0 and <= 1e+06, got '0.05'",
        ),
        (
            lambda r: {**r, "floor": -1.0},
            "floor must be a finite number > 0 and <= 1e+06, got -1.0",
        ),
        (
            lambda r: {**r, "floor": float("nan")},
            "floor must be a finite number > 0 and <= 1e+06, got nan",
        ),
        (lambda r: {k: v for k, v in r.items() if k != "floor"}, "floor is missing"),
        (
            lambda r: {**r, "speed_gains": [1.0, -2.0]},
            "speed_gains[1] must be a finite number >= 0, got -2.0",
        ),
    ],
)
def test_corrupt_commissioning_fields_are_named_in_one_line(tmp_path, monkeypatch, edit, message):
    inline(monkeypatch)
    fake_commissioning(monkeypatch)
    out = tmp_path / "camp"
    run_campaign(loads_campaign(fast(1)), out, progress=False)
    path = out / "commissioning" / "commissioning.json"
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))
    with pytest.raises(ValueError) as e:
        run_campaign(loads_campaign(fast(2)), out, progress=False)
    assert str(e.value) == (
        f"{str(path)!r}: {message}; remove {str(out / 'commissioning')!r} to commission again"
    )


def test_a_truncated_model_or_a_commissioning_file_is_one_line(tmp_path, monkeypatch, capsys):
    inline(monkeypatch)
    fake_commissioning(monkeypatch)
    out = tmp_path / "camp"
    run_campaign(loads_campaign(fast(1)), out, progress=False)
    model = out / "commissioning" / "model.json"
    model.write_text(model.read_text()[:100])
    with pytest.raises(ValueError) as e:
        run_campaign(loads_campaign(fast(2)), out, progress=False)
    assert str(e.value).startswith(f"{str(model)!r}: cannot be read back (")
    assert str(e.value).endswith(
        f"; truncated?); remove {str(out / 'commissioning')!r} to commission again"
    )
    other = tmp_path / "other"
    other.mkdir()
    (other / "commissioning").write_text("not a folder")
    config = tmp_path / "campaign.yaml"
    config.write_text(fast(1))
    from drake_fdi.cli import main

    assert main(["campaign", str(config), "--out", str(other), "--quiet"]) == 2
    assert capsys.readouterr().err == (
        f"drake-fdi: error: --out {str(other)!r}: {str(other / 'commissioning')!r} is a file, "
        "not the commissioning folder: move it away to commission again\n"
    )


def test_the_your_robot_steps_leave_the_checkout_clean_and_show_what_is_printed():
    """docs/your_robot.md: what its commands write into the checkout is in .gitignore,
    and its commissioning transcript has every field the program prints."""
    import fnmatch
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "your_robot.md").read_text()
    ignored = [
        line.strip().lstrip("/")
        for line in (root / ".gitignore").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    steps = "\n".join(re.findall(r"```bash\n(.*?)```", doc, flags=re.S))
    written = [f"{folder}/" for folder in re.findall(r"--out (\S+)", steps)]
    written += [
        f"{folder}ur5_robot.urdf" for folder in re.findall(r'ur5_robot\.urdf" (\S+/)', steps)
    ]
    assert written == ["ur5/", "examples/your_robot/ur5_robot.urdf"]
    for path in written:
        assert any(
            fnmatch.fnmatch(path, pattern) or path.startswith(pattern) for pattern in ignored
        ), path
    transcript = re.search(r"campaign: commissioning: floor .*", doc).group(0)
    source = Path(commission_module.__file__).read_text()
    for field in ("observer thresholds", "isolator noise", "model error covered"):
        assert f", {field} " in source and f", {field} " in transcript, field
