"""The Meshcat replay: one standalone HTML file, rendered in a real (headless) browser."""

import shutil
import socket
import subprocess

import numpy as np
import pytest

import drake_fdi
from drake_fdi.cli import main
from drake_fdi.replay import write_replay
from drake_fdi.results import SimulationResult

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def arm_run():
    fault = drake_fdi.IncreasedResistance(0, 10.0, start=1.0)
    return drake_fdi.simulate_arm([fault], duration=2.0, log_period=1 / 256)


def render(page, tmp_path, *, budget_ms=6000):
    """(screenshot RGB array, console lines) of ``page`` in headless Chromium."""
    shot = tmp_path / "shot.png"
    run = subprocess.run(
        [
            CHROMIUM,
            "--headless=new",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--window-size=900,650",
            "--enable-logging=stderr",
            "--v=0",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={shot}",
            page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    from matplotlib.image import imread

    assert shot.is_file(), run.stderr[-2000:]
    console = [line for line in run.stderr.splitlines() if ":CONSOLE" in line]
    return imread(shot)[..., :3], console


def colored(image, rgb, tol=0.12):
    """How many pixels are within ``tol`` of ``rgb`` (0–1)."""
    return int(np.sum(np.all(np.abs(image - np.asarray(rgb)) < tol, axis=-1)))


def test_replay_is_one_standalone_file_with_the_verdict(arm_run, tmp_path):
    path = write_replay(arm_run, tmp_path / "replay.html")
    text = path.read_text()
    assert path.stat().st_size > 1e5  # the viewer is inlined: no server, no download
    assert "<script" in text and "ws://" not in text.split("drake_fdi_caption")[0][-2000:]
    assert "fault (<span style='color:#e00'>red link</span>): J1-f1 from 1 s" in text
    assert "fault detected at 1.00" in text and "isolated: J1-f1" in text
    assert not list(tmp_path.glob(".*.tmp"))


def test_replay_renders_in_a_headless_browser(arm_run, tmp_path):
    if CHROMIUM is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium)")
    page = write_replay(arm_run, tmp_path / "replay.html")
    image, console = render(page, tmp_path)
    errors = [line for line in console if "Error" in line or "Uncaught" in line]
    assert not errors, errors
    scene = image[40:560]  # above the caption
    assert colored(scene, (0.9, 0.5, 0.1)) > 50  # link 2's orange
    assert colored(scene, (1.0, 0.85, 0.0), tol=0.2) > 50  # the blamed joint's disc
    assert colored(scene, (0.69, 0.26, 0.33), tol=0.1) > 50  # link 1 under the red overlay
    # the check itself: a page with a JavaScript error is caught
    broken = tmp_path / "broken.html"
    broken.write_text("<html><body><script>undefinedFunction();</script></body></html>")
    _, console = render(broken, tmp_path, budget_ms=1000)
    assert any("Uncaught ReferenceError" in line for line in console)


@pytest.mark.sim
def test_replay_of_another_plant(tmp_path):
    """Drake's Acrobot (its URDF has visuals): a fault on its only actuator, the elbow."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    def acrobot(builder):
        plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
        Parser(plant).AddModels(url="package://drake/examples/acrobot/Acrobot.urdf")
        plant.Finalize()
        return plant

    t = np.linspace(0.0, 2.0, 201)
    q = np.stack([0.5 * np.sin(2 * t), 0.8 * np.sin(3 * t)], axis=1)
    result = SimulationResult(
        time=t,
        data={"q": q},
        metadata={
            "faults": [{"kind": "resistance", "actuator": 0, "start": 1.0, "label": "elbow-f1"}],
            "diagnosis": {
                "detection_time": 1.2,
                "status": "isolated",
                "labels": ["elbow-f1"],
                "isolated": [True],
                "magnitude": [0.5],
            },
        },
    )
    path = write_replay(
        result,
        tmp_path / "acrobot.html",
        plant_builder=acrobot,
        camera=((0.0, -5.0, 1.0), (0.0, 0.0, 1.0)),
    )
    assert "elbow-f1 from 1 s" in path.read_text()
    if CHROMIUM is not None:
        image, console = render(path, tmp_path)
        assert not [line for line in console if "Uncaught" in line]
        assert colored(image[40:560], (0.9, 0.05, 0.05), tol=0.3) > 30  # the red link


def test_replay_errors_are_one_line(arm_run, tmp_path):
    with socket.socket() as busy:
        busy.bind(("localhost", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(RuntimeError, match=f"replay: Meshcat could not open port {port}"):
            write_replay(arm_run, tmp_path / "replay.html", port=port)
    assert not (tmp_path / "replay.html").exists()
    with pytest.raises(ValueError, match="result must hold the logged joint positions 'q'"):
        write_replay(SimulationResult(time=np.zeros(2), data={}, metadata={}), tmp_path / "x")
    with pytest.raises(ValueError, match="fps must be in"):
        write_replay(arm_run, tmp_path / "x.html", fps=1e6)
    # checked before a server starts or a frame is recorded
    for port in (80, -5, 7001.7, "abc", True):
        with pytest.raises(ValueError, match=r"port must be an integer in 1024-65535 or None"):
            write_replay(arm_run, tmp_path / "x.html", port=port)
    with pytest.raises(ValueError, match=r"camera\[1\] must have length 3, got length 2"):
        write_replay(arm_run, tmp_path / "x.html", camera=((1, 2, 3), (0, 0)))
    with pytest.raises(ValueError, match=r"path: the folder '.*missing' does not exist"):
        write_replay(arm_run, tmp_path / "missing" / "x.html")
    with pytest.raises(ValueError, match=r"plant_builder must be a function of a DiagramBuilder"):
        write_replay(arm_run, tmp_path / "x.html", plant_builder="arm.urdf")
    with pytest.raises(ValueError, match=r"plant_builder must return the finalized MultibodyPlant"):
        write_replay(arm_run, tmp_path / "x.html", plant_builder=lambda builder: None)


def test_replay_of_a_log_analysed_offline(arm_run, tmp_path):
    from drake_fdi.arm import PAPER_FRICTION
    from drake_fdi.isolation import IsolatorConfig

    plant = drake_fdi.build_arm_diagram(monitor=False).plant
    x = np.hstack([arm_run["q"], arm_run["v"]])
    u = arm_run["commanded_actuation"]
    log = drake_fdi.analyze_log(
        plant, arm_run.time, x, u, model=PAPER_FRICTION, isolator=IsolatorConfig(horizon=0.5)
    )
    text = write_replay(log, tmp_path / "log.html", fps=4).read_text()
    assert "ground truth: not known (a recorded log, analysed offline)" in text
    assert "isolated: J1-f1" in text


def test_replay_closes_its_server(arm_run, tmp_path):
    with socket.socket() as probe:  # a port free now
        probe.bind(("localhost", 0))
        port = probe.getsockname()[1]
    for name in ("first.html", "second.html"):  # the second needs the first's port back
        write_replay(arm_run, tmp_path / name, port=port, fps=4)
    with socket.socket() as again:  # and it is free once write_replay returns
        again.bind(("localhost", port))


@pytest.mark.sim
def test_simulate_replay_flag(tmp_path, capsys):
    status = main(
        [
            "simulate",
            "--fault",
            "resistance:joint=0:magnitude=10:start=0.5",
            "--duration",
            "1",
            "--replay",
            "--quiet",
            "--out",
            str(tmp_path),
        ]
    )
    assert status == 0
    assert (tmp_path / "replay.html").is_file()
    assert "replay.html" in capsys.readouterr().out


def small_result(q):
    t = np.arange(len(q)) / 256.0
    return SimulationResult(time=t, data={"q": np.asarray(q, dtype=float)}, metadata={})


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_replay_refuses_non_finite_positions_up_front(tmp_path, bad):
    q = np.zeros((64, 2))
    q[5, 1] = bad
    q[9, 0] = bad
    with pytest.raises(
        ValueError,
        match=r"^result's q must be finite: sample 5 \(t = 0.01953125 s\) is \[ *0\. +-?(nan|inf)"
        r"\] \(2 such samples\); a replay draws the robot at every frame$",
    ):
        write_replay(small_result(q), tmp_path / "replay.html")
    assert list(tmp_path.iterdir()) == []


def test_replay_to_a_folder_fails_before_writing_anything(tmp_path):
    folder = tmp_path / "replay.html"
    folder.mkdir()
    with pytest.raises(
        ValueError, match=r"^path '.*replay.html' is a folder: give the .html file to write$"
    ):
        write_replay(small_result(np.zeros((64, 2))), folder)
    assert list(tmp_path.iterdir()) == [folder] and list(folder.iterdir()) == []


def test_replay_that_fails_while_writing_leaves_no_temporary_file(arm_run, tmp_path, monkeypatch):
    import errno
    import os

    import drake_fdi.replay as replay

    real_fdopen = os.fdopen

    class Full:
        def __init__(self, fd):
            self.f = real_fdopen(fd, "w", encoding="utf-8")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, text):
            self.f.write(text[:1000])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(replay.os, "fdopen", lambda fd, mode, **options: Full(fd))
    with pytest.raises(OSError, match="No space left on device"):
        write_replay(arm_run, tmp_path / "replay.html", fps=4)
    assert list(tmp_path.iterdir()) == []
