"""Logs played onto LCM as status messages, with a fault injected (issue 19)."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from drake import lcmt_iiwa_status, lcmt_panda_status
from pydrake.lcm import DrakeLcm
from synthetic_logs import arm_log, arm_plant_from_urdf, write_csv, write_npz

from drake_fdi.cli import main
from drake_fdi.player import InjectedFault, parse_injection, play, read_recording


@pytest.fixture(scope="module")
def plant():
    return arm_plant_from_urdf()


@pytest.fixture(scope="module")
def log(plant):
    return arm_log(plant, duration=1.0)


def text_run(folder, n=50, joints=7):
    """A run in plain text as the shared Panda run is laid out."""
    folder.mkdir()
    t = 0.001 * np.arange(n) + 5.0
    rng = np.random.default_rng(0)
    q, v, tau = (rng.normal(size=(n, joints)) for _ in range(3))
    np.savetxt(folder / "time.txt", t)
    for name, a in (("positions", q), ("velocity", v), ("torques", tau)):
        np.savetxt(folder / f"{name}.txt", a.ravel())
    return t, q, v, tau


def test_a_text_run_is_read_with_its_torque_in_both_fields(tmp_path):
    t, q, v, tau = text_run(tmp_path / "run")
    recording = read_recording(tmp_path / "run")
    np.testing.assert_allclose(recording.time, t - t[0], atol=1e-12)
    np.testing.assert_array_equal(recording.position, q)
    np.testing.assert_array_equal(recording.commanded, tau)
    np.testing.assert_array_equal(recording.measured, tau)
    assert recording.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert read_recording(tmp_path / "run", message="iiwa").joint_names[0] == "iiwa_joint_1"


def test_bad_text_runs_are_refused_naming_the_file(tmp_path):
    text_run(tmp_path / "run")
    (tmp_path / "run" / "velocity.txt").write_text("1\n2\n")
    with pytest.raises(ValueError) as e:
        read_recording(tmp_path / "run")
    assert str(e.value) == (
        f"'{tmp_path}/run/velocity.txt' holds 2 numbers; 7 per sample of time.txt (50 "
        "samples) are 350"
    )
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"is a folder without \['time.txt', 'positions.txt'"):
        read_recording(tmp_path / "empty")


def test_csv_and_npz_logs_are_read_for_a_plant(plant, log, tmp_path):
    t, x, u = log
    for path in (write_csv(tmp_path / "a.csv", t, x, u), write_npz(tmp_path / "a.npz", t, x, u)):
        recording = read_recording(path, plant=plant)
        assert recording.joint_names == ("J1", "J2")
        np.testing.assert_array_equal(recording.velocity, x[:, 2:])
        np.testing.assert_array_equal(recording.commanded, u)
    with pytest.raises(ValueError, match=r"^plant: a log file .* is read for a plant"):
        read_recording(tmp_path / "a.csv")


def test_an_injected_loss_of_efficiency_changes_only_the_command_after_the_onset(plant, log):
    t, x, u = log
    recording = read_recording_of(t, x, u)
    faulty = InjectedFault("efficiency", 1, 0.25, start=0.5, end=0.8).apply(recording)
    on = (t >= 0.5) & (t < 0.8)
    np.testing.assert_array_equal(faulty.commanded[on, 1], u[on, 1] / 0.75)
    np.testing.assert_array_equal(faulty.commanded[~on], u[~on])
    np.testing.assert_array_equal(faulty.commanded[:, 0], u[:, 0])
    np.testing.assert_array_equal(faulty.measured, u)  # what the joint felt: as recorded
    np.testing.assert_array_equal(faulty.velocity, recording.velocity)
    resisted = InjectedFault("resistance", 0, 2.0, start=0.5).apply(recording)
    after = t >= 0.5
    np.testing.assert_allclose(
        resisted.commanded[after, 0], u[after, 0] + 2.0 * np.tanh(x[after, 2] / 1e-2)
    )


def read_recording_of(t, x, u):
    from drake_fdi.player import Recording

    return Recording(t, x[:, :2], x[:, 2:], u, u.copy(), ("J1", "J2"), "the arm")


def test_injections_parse_like_simulates_faults():
    names = tuple(f"panda_joint{i}" for i in range(1, 8))
    fault = parse_injection("efficiency:joint=3:magnitude=0.1:start=14", names)
    assert fault == InjectedFault("efficiency", 3, 0.1, start=14.0)
    assert fault.describe(names) == (
        "loss of efficiency K = 0.1 (command = recorded torque / (1 - K)) on joint 3 "
        "(panda_joint4) from t = 14 s"
    )
    assert parse_injection("efficiency:joint=panda_joint2:fraction=0.2", names).joint == 1
    cases = {
        "locked:joint=1": "--inject 'locked:joint=1': unknown kind 'locked'; expected one of "
        "efficiency, resistance",
        "efficiency:joint=9:magnitude=0.1": "--inject 'efficiency:joint=9:magnitude=0.1': joint "
        "must be one of 0 (panda_joint1), 1 (panda_joint2), 2 (panda_joint3), 3 (panda_joint4), "
        "4 (panda_joint5), 5 (panda_joint6), 6 (panda_joint7), got 9",
        "efficiency:joint=1:magnitude=1": "--inject 'efficiency:joint=1:magnitude=1': magnitude "
        "must be < 1 for a loss of efficiency (K = 1: the actuator delivers nothing, no command "
        "makes the recorded torque), got 1.0",
        "efficiency:joint=1": "--inject 'efficiency:joint=1': give magnitude=",
        "efficiency:joint=1:magnitude=0.1:speed=2": "--inject "
        "'efficiency:joint=1:magnitude=0.1:speed=2': unknown field 'speed'; expected joint, "
        "magnitude, start, end",
        "efficiency:joint=1:magnitude=x": "--inject 'efficiency:joint=1:magnitude=x': magnitude "
        "must be a number, got 'x'",
    }
    for text, message in cases.items():
        with pytest.raises(ValueError) as e:
            parse_injection(text, names)
        assert str(e.value) == message


def test_play_publishes_every_sample_with_its_utime(plant, log):
    t, x, u = log
    lcm = DrakeLcm("memq://")
    got = []
    lcm.Subscribe("ARM", lambda b: got.append(lcmt_panda_status.decode(b)))
    result = play(read_recording_of(t, x, u), lcm, channel="ARM", rate=None, utime_start=7)
    lcm.HandleSubscriptions(0)
    assert result["messages"] == len(t) == len(got)
    assert [m.utime for m in got[:3]] == [7, 1007, 2007]
    np.testing.assert_array_equal([m.joint_torque_desired for m in got], u)
    np.testing.assert_array_equal([m.joint_velocity for m in got], x[:, 2:])
    iiwa = []
    lcm.Subscribe("IIWA", lambda b: iiwa.append(lcmt_iiwa_status.decode(b)))
    play(read_recording_of(t[:5], x[:5], u[:5]), lcm, channel="IIWA", message="iiwa", rate=None)
    lcm.HandleSubscriptions(0)
    # the iiwa's torques are negative with respect to Drake's conventions
    np.testing.assert_array_equal([m.joint_torque_commanded for m in iiwa], -u[:5])


def test_play_keeps_the_logs_timing(plant, log):
    t, x, u = log
    lcm = DrakeLcm("memq://")
    started = time.perf_counter()
    result = play(read_recording_of(t[:201], x[:201], u[:201]), lcm, rate=2.0)
    wall = time.perf_counter() - started
    assert 0.1 - 0.005 < wall < 0.1 + 0.1  # 0.2 s of the log at twice its speed
    stopped = play(read_recording_of(t, x, u), lcm, rate=None, stop=lambda: True)
    assert result["messages"] == 201 and stopped["messages"] == 0


def test_play_command_line_errors_are_one_line(tmp_path, capsys):
    cases = [
        (
            ["play", str(tmp_path), "--lcm-url", f"file://{tmp_path}/a.lcmlog"],
            f"--lcm-url 'file://{tmp_path}/a.lcmlog': play writes; an LCM log URL needs ?mode=w "
            "(or ?mode=a)",
        ),
        (
            ["play", str(tmp_path), "--lcm-url", "memq://", "--message", "ur5"],
            "--message must be one of panda, iiwa, got 'ur5'",
        ),
        (
            ["play", str(tmp_path / "none"), "--lcm-url", "memq://"],
            f"LOG '{tmp_path}/none' does not exist",
        ),
        (
            ["play", str(tmp_path), "--lcm-url", "memq://", "--rate", "fast"],
            "--rate must be a number, got 'fast'",
        ),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        assert capsys.readouterr().err == f"drake-fdi: error: {message}\n"
    text_run(tmp_path / "run")
    argv = ["play", str(tmp_path / "run"), "--lcm-url", "memq://", "--inject"]
    assert main([*argv, "efficiency:joint=3:magnitude=0.1:start=99"]) == 2
    assert capsys.readouterr().err == (
        "drake-fdi: error: --inject 'efficiency:joint=3:magnitude=0.1:start=99': start = 99 s "
        "is after the log's end (0.049 s)\n"
    )


def test_play_writes_a_bag_with_the_injected_command(plant, log, tmp_path, capsys):
    """play --bag: the text run's joints, the injected command as effort (or on a
    second topic, the measured torque on the first); read back as a log and a recording."""
    pytest.importorskip("rosbags")
    from drake_fdi.logs import BagOptions, load_log
    from drake_fdi.player import write_recording_bag

    t, q, v, tau = text_run(tmp_path / "run", n=200)
    inject = "efficiency:joint=2:magnitude=0.2:start=0.1"
    argv = ["play", str(tmp_path / "run"), "--inject", inject, "--bag", str(tmp_path / "bag")]
    assert main([*argv, "--out-command-topic", "/cmd"]) == 0, capsys.readouterr().err
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"wrote 200 messages (0.199 s) into {tmp_path / 'bag'} as /joint_states JointState "
        "(joints panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, "
        "panda_joint6, panda_joint7; /joint_states's effort = the measured torque, /cmd's = "
        "the commanded torque)"
    )
    panda = read_recording(tmp_path / "run")
    injected = parse_injection(inject).apply(panda)
    on = panda.time >= 0.1
    assert np.allclose(injected.commanded[on, 2], tau[on, 2] / 0.8)
    for topic, expected in ((None, tau), ("/cmd", injected.commanded)):
        bag = tmp_path / "bag"
        names = tuple(f"panda_joint{i}" for i in range(1, 8))
        got = _seven_joint_bag(bag, names, BagOptions(command_topic=topic), load_log)
        np.testing.assert_allclose(got[0], t - t[0], atol=1e-9)
        np.testing.assert_array_equal(got[1], q)
        np.testing.assert_array_equal(got[2], v)
        np.testing.assert_array_equal(got[3], expected)
    # a bag in, a recording out: the arm's CSV log through a bag
    write_recording_bag(
        read_recording(write_csv(tmp_path / "a.csv", *log), plant=plant), tmp_path / "arm.mcap"
    )
    recording = read_recording(tmp_path / "arm.mcap", plant=plant)
    np.testing.assert_array_equal(recording.position, log[1][:, :2])
    np.testing.assert_array_equal(recording.commanded, log[2])
    assert recording.notes[1] == "joints by name: the messages' J1, J2 -> the plant's J1, J2"


def _seven_joint_bag(bag, names, options, load_log):
    """(t, q, v, u) of a 7-joint bag, read for a plant of seven revolute joints."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RevoluteJoint, SpatialInertia, UnitInertia

    plant = MultibodyPlant(0.0)
    parent = plant.world_body()
    for i, name in enumerate(names):
        body = plant.AddRigidBody(
            f"link{i}", SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
        )
        joint = plant.AddJoint(
            RevoluteJoint(name, parent.body_frame(), body.body_frame(), [0.0, 0.0, 1.0])
        )
        plant.AddJointActuator(f"{name}_actuator", joint)
        parent = body
    plant.Finalize()
    t, x, u, _ = load_log(bag, plant, bag=options)
    return t, x[:, :7], x[:, 7:], u


def test_play_bag_errors_are_one_line(tmp_path, capsys):
    text_run(tmp_path / "run")
    (tmp_path / "taken").mkdir()
    run = str(tmp_path / "run")
    cases = [
        (["play", run], "give --lcm-url URL (publish on LCM) or --bag OUT (write a ROS 2 bag)"),
        (
            ["play", run, "--lcm-url", "memq://", "--bag", str(tmp_path / "b")],
            "give --lcm-url URL (publish on LCM) or --bag OUT (write a ROS 2 bag)",
        ),
        (
            ["play", run, "--bag", str(tmp_path / "taken")],
            f"--bag '{tmp_path}/taken' exists: play writes a new bag",
        ),
        (
            ["play", run, "--bag", str(tmp_path / "b.mcap"), "--storage", "sqlite3"],
            f"--storage sqlite3: --bag '{tmp_path}/b.mcap' is a single MCAP file",
        ),
        (
            ["play", run, "--bag", str(tmp_path / "b"), "--topic", "/js"],
            f"--topic is for ROS 2 bags (a rosbag2 folder or a .mcap file); '{run}' is not one",
        ),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        assert capsys.readouterr().err == f"drake-fdi: error: {message}\n"


def test_monitor_command_line_errors_are_one_line(tmp_path, capsys):
    cases = [
        (
            ["monitor", "--lcm-url", "memq://", "--out", str(tmp_path / "o"), "--torque", "x"],
            "--torque must be one of commanded, measured, commanded+gravity, got 'x'",
        ),
        (
            ["monitor", "--lcm-url", "tcp://x", "--out", str(tmp_path / "o")],
            "--lcm-url 'tcp://x': unknown LCM provider 'tcp'; expected memq:// (one process), "
            "udpm://GROUP:PORT?ttl=N (a network) or file:///PATH (an LCM log)",
        ),
        (
            [
                "monitor",
                "--lcm-url",
                "memq://",
                "--out",
                str(tmp_path / "o"),
                "--threshold",
                "a.json",
            ],
            "--threshold: cannot read the calibration file 'a.json': No such file or directory",
        ),
        (
            ["monitor", "--lcm-url", "memq://", "--out", str(tmp_path / "o"), "--joints", "J1,J9"],
            "--joints: no 1-dof joint 'J9' in the plant; its joints: ['J1', 'J2']",
        ),
        (
            [
                "monitor",
                "--lcm-url",
                "memq://",
                "--out",
                str(tmp_path / "o"),
                "--publish-rate",
                "0",
            ],
            "--publish-rate must be in (0, 10000], got '0'",
        ),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        assert capsys.readouterr().err == f"drake-fdi: error: {message}\n"


@pytest.fixture(scope="module")
def arm_lcm_log(plant, tmp_path_factory):
    """A 4 s log of the arm played into an LCM log at twice its timing (the LCM log
    keeps that timing: a monitor reading it receives 2 s of log per second)."""
    folder = tmp_path_factory.mktemp("lcmlog")
    t, x, u = arm_log(plant, duration=4.0)
    log = write_csv(folder / "arm.csv", t, x, u)
    lcmlog = folder / "arm.lcmlog"
    played = subprocess.run(
        [*DRAKE_FDI, "play", str(log), "--lcm-url", f"file://{lcmlog}?mode=w", "--rate", "2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert played.returncode == 0, played.stderr
    return lcmlog, (t, x, u)


DRAKE_FDI = [sys.executable, "-m", "drake_fdi.cli"]


@pytest.mark.sim
@pytest.mark.parametrize("stop", ["SIGKILL", "SIGTERM"])
def test_a_stopped_monitor_leaves_a_log_of_whole_lines(plant, arm_lcm_log, tmp_path, stop):
    """kill -9 of a monitor reading an LCM log at its timing: what it recorded is a log
    of whole lines that holds all but (at most) the last second it received. SIGTERM: a
    clean stop, the diagnosis written."""
    import signal

    lcmlog, (t, x, u) = arm_lcm_log
    out = tmp_path / "rec"
    monitor = subprocess.Popen(
        [*DRAKE_FDI, "monitor", "--lcm-url", f"file://{lcmlog}", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    csv = out / "log.csv"
    try:
        deadline = time.monotonic() + 60
        while not csv.is_file():  # the first message came (the log replays from here)
            assert time.monotonic() < deadline, "the monitor recorded nothing in 60 s"
            time.sleep(0.01)
        first = time.monotonic()
        time.sleep(1.2)
        monitor.send_signal(getattr(signal, stop))
        received = 2.0 * (time.monotonic() - first)  # s of the log it had received, about
    finally:
        code = monitor.wait(timeout=30)
    from drake_fdi.logs import load_log

    assert csv.read_text().endswith("\n")  # whole lines only
    tr, xr, ur, _ = load_log(csv, plant)
    assert tr[-1] >= received - 2.0 * 1.0  # at most 1 s of wall time (2 s of log) lost
    np.testing.assert_array_equal(xr[:, 2:], x[: len(tr), 2:])
    np.testing.assert_array_equal(ur, u[: len(tr)])
    if stop == "SIGKILL":
        assert code == -signal.SIGKILL and not (out / "diagnosis.json").exists()
        return
    assert code == 0
    saved = json.loads((out / "diagnosis.json").read_text())
    assert saved["stream"]["samples"] == len(tr) and saved["summary"] == "no fault detected"
    events = (out / "verdicts.jsonl").read_text().splitlines()
    assert json.loads(events[-1])["event"] == "stop"


def test_play_never_overwrites_its_input_and_bounds_its_rate_and_utime(
    plant, log, tmp_path, capsys
):
    npz = write_npz(tmp_path / "log.npz", *log)
    for url in (f"file://{npz}?mode=w", f"file://{tmp_path}/./log.npz?mode=w"):
        assert main(["play", str(npz), "--lcm-url", url]) == 2
        assert capsys.readouterr().err == (
            f"drake-fdi: error: --lcm-url {url!r} would overwrite LOG's {str(npz)!r}: play "
            "never overwrites its input\n"
        )
    assert np.load(npz)["time"].shape == log[0].shape  # still the log
    text_run(tmp_path / "run")
    inside = tmp_path / "run" / "time.txt"
    assert main(["play", str(tmp_path / "run"), "--lcm-url", f"file://{inside}?mode=w"]) == 2
    assert "would overwrite LOG's" in capsys.readouterr().err
    for flag, value, message in (
        ("--rate", "1e-9", "--rate must be in [0.01, 1e+06), got '1e-9'"),
        (
            "--utime-start",
            "9223372036854775807",
            "--utime-start must be in [0, 4.61169e+18), got '9223372036854775807'",
        ),
        ("--utime-start", "-5", "--utime-start must be in [0, 4.61169e+18), got '-5'"),
    ):
        assert main(["play", str(npz), "--lcm-url", "memq://", flag, value]) == 2
        assert capsys.readouterr().err == f"drake-fdi: error: {message}\n"


def test_an_lcm_log_counts_only_its_whole_events(arm_lcm_log, tmp_path):
    from drake_fdi.lcm_messages import count_lcm_log_events

    lcmlog, (t, _, _) = arm_lcm_log
    assert count_lcm_log_events(lcmlog) == len(t)
    torn = tmp_path / "torn.lcmlog"
    data = lcmlog.read_bytes()
    torn.write_bytes(data[: len(data) // 2 + 3])  # a full disk cuts an event in two
    assert 0 < count_lcm_log_events(torn) < len(t) // 2 + 1


@pytest.mark.sim
def test_play_onto_a_full_disk_says_so_and_leaves_no_partial_log(plant, log, tmp_path):
    """LCM drops what it cannot write without a word ('published 20481 messages', exit
    0, 5091 events in the log): a file size limit stands in for the full disk."""
    csv = write_csv(tmp_path / "arm.csv", *log)
    out = tmp_path / "out.lcmlog"
    script = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))\n"
        "from drake_fdi.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    played = subprocess.run(
        [sys.executable, "-c", script, "play", str(csv), "--lcm-url", f"file://{out}?mode=w"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert played.returncode == 2, played.stdout
    last = played.stderr.strip().splitlines()[-1]
    assert last.startswith(f"drake-fdi: error: --lcm-url 'file://{out}?mode=w': the LCM log holds ")
    assert last.endswith(
        f" of the {len(log[0])} messages published (is the disk full?); removed it (outputs "
        "are whole or absent)"
    )
    assert not out.exists()
