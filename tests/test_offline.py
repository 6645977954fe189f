"""analyze_log, log files and the identify/analyze commands (issue 9)."""

import json

import numpy as np
import pytest

import drake_fdi
from drake_fdi import Status, analyze_log
from drake_fdi.arm import PAPER_FRICTION, two_link_arm_urdf
from drake_fdi.cli import main
from drake_fdi.logs import load_log, plant_from_urdf


def log_of(result):
    return result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]


@pytest.fixture(scope="module")
def faulty_run():
    return drake_fdi.simulate_arm(
        [drake_fdi.IncreasedResistance(0, 5.0, 4.0), drake_fdi.LossOfEfficiency(1, 0.1, 4.0)],
        duration=7.0,
    )


def test_offline_pipeline_matches_the_blocks(faulty_run, arm_plant):
    offline = analyze_log(arm_plant, *log_of(faulty_run), model=PAPER_FRICTION)
    online, off = faulty_run.diagnosis, offline.diagnosis
    assert abs(off.detection_time - online.detection_time) < 1 / 1024  # within one sample
    assert off.status == online.status == Status.ISOLATED
    assert off.isolated_faults.keys() == online.isolated_faults.keys() == {"J1-f1", "J2-f2"}
    for label, k in online.isolated_faults.items():
        assert off.isolated_faults[label] == pytest.approx(k, rel=2e-3)
    # σ of the inactive patterns is sensitive to t_F (witness-exact online, interpolated
    # between 1/128 s decisions offline): measured within 6e-3.
    np.testing.assert_allclose(off.correlation, online.correlation, atol=1e-2)
    np.testing.assert_allclose(offline["residual"][:, 0], faulty_run["residual"][:, 0], atol=2e-3)
    assert offline.pattern_labels == faulty_run.pattern_labels
    assert offline["status"][-1, 0] == Status.ISOLATED
    assert np.all(offline["detected"][offline.time < off.detection_time] == 0)


def test_irregular_sample_times_are_fine(faulty_run, arm_plant):
    t, x, u = log_of(faulty_run)
    rng = np.random.default_rng(1)
    keep = np.sort(rng.choice(len(t), size=len(t) // 2, replace=False))  # jitter ~1-9 ms
    offline = analyze_log(arm_plant, t[keep], x[keep], u[keep], model=PAPER_FRICTION)
    assert abs(offline.diagnosis.detection_time - faulty_run.diagnosis.detection_time) < 0.01
    assert offline.diagnosis.isolated_faults.keys() == {"J1-f1", "J2-f2"}


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda t, x, u: (t, x, u[:, :1]), r"u must have shape \(\d+, 2\), got \(\d+, 1\)"),
        (lambda t, x, u: (t[::-1], x, u), r"t must be increasing; sample 1"),
        (
            lambda t, x, u: (t, np.where(np.arange(len(t))[:, None] == 5, np.inf, x), u),
            r"x must be finite \(and not absurd\); sample 5 \(t = 0.0048828125\)",
        ),
    ],
)
def test_bad_logs_are_refused_naming_the_array_and_sample(faulty_run, arm_plant, change, message):
    with pytest.raises(ValueError, match=message):
        analyze_log(arm_plant, *change(*log_of(faulty_run)), model=PAPER_FRICTION)


def test_the_configs_window_and_detection_period_hold_unless_given(arm_plant):
    from drake_fdi import DetectorConfig, MonitorConfig
    from drake_fdi.offline import monitor_of_log

    config = MonitorConfig(window=2.0, detector=DetectorConfig(sample_period=1 / 64))
    kernel = monitor_of_log(arm_plant, model=PAPER_FRICTION, config=config)
    assert (kernel.window, kernel.detector_period) == (2.0, 1 / 64)
    given = monitor_of_log(
        arm_plant, model=PAPER_FRICTION, config=config, window=0.5, detection_period=1 / 32
    )
    assert (given.window, given.detector_period) == (0.5, 1 / 32)
    assert (config.window, config.detector.sample_period) == (2.0, 1 / 64)  # not changed
    default = monitor_of_log(arm_plant, model=PAPER_FRICTION)
    assert (default.window, default.detector_period) == (1.0, 1 / 128)
    t = np.arange(0.0, 1.0, 1 / 1024)
    x, u = np.zeros((len(t), 4)), np.zeros((len(t), 2))
    result = analyze_log(arm_plant, t, x, u, model=PAPER_FRICTION, config=config)
    assert result.metadata["window"] == 2.0


def test_csv_logs_by_joint_name(tmp_path, faulty_run):
    plant = plant_from_urdf(two_link_arm_urdf())
    t, x, u = log_of(faulty_run)
    path = tmp_path / "log.csv"
    header = "time,q:J1,v:J1,u:J1,q:J2,v:J2,u:J2"  # any order of named columns
    rows = np.column_stack([t, x[:, 0], x[:, 2], u[:, 0], x[:, 1], x[:, 3], u[:, 1]])
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.17g")
    t2, x2, u2, info = load_log(path, plant)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(u2, u)
    assert info["at_rest"] == []
    path.write_text("time,q:J1,q:elbow\n0,0,0\n")
    with pytest.raises(
        ValueError,
        match=r"column 'q:elbow': no 1-dof joint 'elbow'; joints: "
        r"\['J1', 'J2'\]",
    ):
        load_log(path, plant)


@pytest.mark.sim
def test_identify_then_analyze_on_the_command_line(tmp_path, capsys):
    nominal, faulty = tmp_path / "nominal", tmp_path / "faulty"
    assert (
        main(["simulate", "--no-monitor", "--duration", "8", "--quiet", "--out", str(nominal)]) == 0
    )
    assert (
        main(
            [
                "simulate",
                "--no-monitor",
                "--duration",
                "8",
                "--quiet",
                "--fault",
                "efficiency:joint=1:magnitude=0.05:start=5",
                "--out",
                str(faulty),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert (
        main(
            [
                "identify",
                str(nominal / "log.npz"),
                "--prior-mass-error",
                "0.05",
                "--prior-friction-error",
                "0.2",
                "--out",
                str(tmp_path / "model"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "fold 0: held-out residual std" in out
    report = json.loads((tmp_path / "model" / "identification.json").read_text())
    assert all(f["heldout_std"] < 1e-2 < f["prior_heldout_std"] for f in report["folds"])
    assert (tmp_path / "model" / "identification.png").read_bytes()[:4] == b"\x89PNG"
    assert (
        main(
            [
                "analyze",
                str(faulty / "log.npz"),
                "--model",
                str(tmp_path / "model" / "model.json"),
                "--calibrate",
                str(nominal / "log.npz"),
                "--out",
                str(tmp_path / "analysis"),
            ]
        )
        == 0
    )
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("fault detected at 5.0") and "J2-f2" in last
    result = drake_fdi.SimulationResult.load(tmp_path / "analysis" / "analysis.npz")
    assert result.diagnosis.isolated_faults == pytest.approx({"J2-f2": 0.05}, rel=0.02)
    # the same threshold from a calibration file (what a campaign's commissioning saves)
    plant = drake_fdi.build_arm_diagram(monitor=False).plant
    model = drake_fdi.EnergyModel.load(tmp_path / "model" / "model.json", plant)
    t, x, u = drake_fdi.SimulationResult.load(nominal / "log.npz").monitor_log()
    drake_fdi.calibrate_threshold(plant, t, x, u, model=model).save(tmp_path / "cal.json")
    argv = ["analyze", str(faulty / "log.npz"), "--model", str(tmp_path / "model" / "model.json")]
    out = str(tmp_path / "analysis2")
    assert main([*argv, "--threshold", str(tmp_path / "cal.json"), "--out", out]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == last
    calibration = drake_fdi.ThresholdCalibration.load(tmp_path / "cal.json")
    assert calibration.false_alarm_rate == 0.01 and calibration.rate_duration == 8.0
    assert any(
        line.startswith(
            f"threshold: --threshold {tmp_path / 'cal.json'}: th = {calibration.margin:.4g} × "
            f"max |r_E| {calibration.covered:.4g} J = {calibration.floor:.4g} J; false "
            "alarms: 1 % stated per 8 s run, "
        )
        and "; model band: 3 x max(0, s - s0), s0 = " in line
        for line in lines
    ), lines
    # A constant --threshold is constant, with an identified model too: no model band
    # unless asked, and the line says so; --model-band on adds z·s over s0 = 0.
    th = drake_fdi.ThresholdCalibration.load(tmp_path / "cal.json").floor
    for band, name in (("auto", "constant"), ("on", "banded")):
        out = str(tmp_path / name)
        argv2 = [*argv, "--threshold", f"{th:.6g}", "--model-band", band, "--out", out]
        assert main(argv2) == 0
        lines = capsys.readouterr().out.splitlines()
        trace = drake_fdi.SimulationResult.load(tmp_path / name / "analysis.npz")["threshold"]
        if band == "auto":
            assert np.ptp(trace[np.isfinite(trace)]) == 0.0
            assert lines[-2] == (
                f"threshold: th = {float(f'{th:.6g}'):g} J (constant, --threshold); model "
                "band: off (no calibration says what the floor covers; --model-band on adds it)"
            )
        else:
            finite = trace[np.isfinite(trace)]
            assert finite.min() == pytest.approx(th, rel=1e-5) and finite.max() > 1.01 * th
            assert "; model band: 3 x max(0, s - s0), s0 = 0 J; th ran " in lines[-2]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["identify", "nowhere.npz", "--out", "o"], "LOG 'nowhere.npz' is not a file"),
        (
            ["analyze", "{log}", "--threshold", "1", "--calibrate", "{log}", "--out", "o"],
            "--threshold and --calibrate: give one of them",
        ),
        (["identify", "{log}", "--urdf", "no.urdf", "--out", "o"], "--urdf: cannot read"),
        (
            ["analyze", "{log}", "--threshold", "no.json", "--out", "o"],
            "--threshold 'no.json' is not a file",
        ),
        (["identify", "{log}", "--window", "-1", "--out", "o"], r"--window must be in \(0"),
    ],
)
@pytest.mark.sim
def test_offline_command_errors_are_one_line(tmp_path, capsys, argv, message):
    log = tmp_path / "log.npz"
    drake_fdi.simulate_arm(duration=0.5, monitor=False).save(log)
    argv = [
        a.replace("{log}", str(log)).replace("o", str(tmp_path / "o"))
        if a == "o"
        else a.replace("{log}", str(log))
        for a in argv
    ]
    status = main(argv)
    err = capsys.readouterr().err
    assert (
        status == 2
        and err.count("\n") == 1
        and message.split("\\")[0][:20] in err
        or __import__("re").search(message, err)
    ), err


@pytest.mark.sim
def test_commands_read_the_measured_signals_of_a_sensed_log_by_default(tmp_path, capsys):
    from drake_fdi.sensing import SensingConfig

    log = tmp_path / "log.npz"
    drake_fdi.simulate_arm(duration=6.0, monitor=False, sensing=SensingConfig()).save(log)
    model = tmp_path / "model"
    assert main(["identify", str(log), "--out", str(model)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(
        f"read {log}: the measured signals q_measured, v_measured, actuation_measured ("
    )
    argv = ["analyze", str(log), "--model", str(model / "model.json"), "--threshold", "1"]
    assert main([*argv, "--true-state", "--out", str(tmp_path / "a")]) == 0
    assert (
        capsys.readouterr()
        .out.splitlines()[0]
        .startswith(
            f"read {log}: the true state q, v and commanded_actuation (not the measured signals)"
        )
    )


# --- issue 21, item 5: every command error is one line naming the file and what -------


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A 6 s log of the arm (no simulation) and the arm's own model file."""
    from synthetic_logs import arm_log, arm_plant_from_urdf, write_npz

    from drake_fdi.model import EnergyModel

    folder = tmp_path_factory.mktemp("synthetic")
    plant = arm_plant_from_urdf()
    log = write_npz(folder / "log.npz", *arm_log(plant, duration=6.0))
    EnergyModel.of_plant(plant, PAPER_FRICTION.for_plant(plant)).save(folder / "model.json")
    return log, json.loads((folder / "model.json").read_text())


def one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.removeprefix("drake-fdi: error: ").rstrip("\n")


def without(data, *keys):
    data = json.loads(json.dumps(data))
    inner = data
    for key in keys[:-1]:
        inner = inner[key]
    del inner[keys[-1]]
    return data


MODEL_KEY = (
    "no key {!r} where the model's data needs one (a model file is what drake-fdi identify "
    "writes: format, bodies, friction)"
)


@pytest.mark.parametrize(
    "keys, message",
    [
        (("friction",), MODEL_KEY.format("friction")),
        (("bodies",), MODEL_KEY.format("bodies")),
        (("bodies", "link1", "mass"), "bodies['link1'] has no 'mass'"),
    ],
)
def test_a_model_file_without_a_key_is_named(tmp_path, capsys, synthetic, keys, message):
    log, data = synthetic
    model = tmp_path / "model.json"
    model.write_text(json.dumps(without(data, *keys)))
    argv = ["analyze", str(log), "--model", str(model), "--out", str(tmp_path / "o")]
    assert one_line_error(capsys, argv) == f"--model {str(model)!r}: {message}"


def test_a_model_file_of_another_robot_is_named(tmp_path, capsys, synthetic):
    log, data = synthetic
    model = tmp_path / "model.json"
    model.write_text(json.dumps(data))
    urdf = tmp_path / "other.urdf"
    urdf.write_text(
        two_link_arm_urdf().read_text().replace('"link1"', '"upper"').replace('"link2"', '"fore"')
    )
    argv = [
        "analyze",
        str(log),
        "--model",
        str(model),
        "--urdf",
        str(urdf),
        "--out",
        str(tmp_path / "o"),
    ]
    assert one_line_error(capsys, argv) == (
        f"--model {str(model)!r}: its bodies do not match the robot's (--urdf {str(urdf)!r}): "
        "missing ['fore', 'upper'], unknown ['link1', 'link2']"
    )


@pytest.mark.parametrize(
    "content, message",
    [
        (
            "[1]",
            "must hold a JSON object (a friction model, or a model file with one under "
            "'friction'), got list",
        ),
        (
            "{",
            "not JSON: Expecting property name enclosed in double quotes: line 1 column 2 (char 1)",
        ),
        (
            '{"kind": "bogus"}',
            "friction kind must be coulomb_viscous, sigmoid or corrected, got 'bogus'",
        ),
    ],
)
def test_a_bad_friction_file_is_named(tmp_path, capsys, synthetic, content, message):
    friction = tmp_path / "friction.json"
    friction.write_text(content)
    for command in ("identify", "analyze"):
        argv = [
            command,
            str(synthetic[0]),
            "--friction",
            str(friction),
            "--out",
            str(tmp_path / "o"),
        ]
        assert one_line_error(capsys, argv) == f"--friction {str(friction)!r}: {message}"


def test_a_log_with_lost_samples_is_named_by_identify(tmp_path, capsys, synthetic):
    log = tmp_path / "log.npz"
    with np.load(synthetic[0]) as f:
        arrays = dict(f)
    arrays["v"][7, 1] = np.nan
    np.savez(log, **arrays)
    err = one_line_error(capsys, ["identify", str(log), "--out", str(tmp_path / "o")])
    assert err.startswith(
        f"LOG {str(log)!r}: x must be finite (and not absurd); sample 7 (t = 0.007) is ["
    )
    assert err.endswith(" nan]")


def test_the_python_api_refuses_sample_indices_as_time_stamps(arm_plant):
    """What the command line refuses, the functions refuse too: identify returned a model,
    calibrate a floor of 104 J and analyze "detected at 18.57 s" on a 6 s log whose time
    was its sample numbers."""
    from synthetic_logs import arm_log

    from drake_fdi.calibration import calibrate_threshold

    _, x, u = arm_log(arm_plant, duration=6.0)
    indices = np.arange(len(x), dtype=float)
    message = (
        r"^t holds whole numbers a step of 1 apart \(0, 1, \.\.\., 5999\): they look like "
        r"sample indices \(or milliseconds\), not seconds; give the time stamps in seconds$"
    )
    for call in (
        lambda: analyze_log(arm_plant, indices, x, u, model=PAPER_FRICTION),
        lambda: calibrate_threshold(arm_plant, indices, x, u, model=PAPER_FRICTION),
        lambda: drake_fdi.identify_energy_model(arm_plant, indices, x, u, friction=PAPER_FRICTION),
    ):
        with pytest.raises(ValueError, match=message):
            call()
