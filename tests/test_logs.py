"""Log files (issue 21, item 2): every column once, time in seconds, the measured
signals by default, and a one-line error naming the file for everything else."""

import json
import re
import zipfile

import numpy as np
import pytest
from synthetic_logs import ARM_HEADER, arm_log, arm_plant_from_urdf, write_csv, write_npz

from drake_fdi.arm import two_link_arm_urdf
from drake_fdi.cli import main
from drake_fdi.logs import MAX_SAMPLE_PERIOD, MIN_SAMPLE_PERIOD, load_log, plant_from_urdf


@pytest.fixture(scope="module")
def plant():
    return arm_plant_from_urdf()


@pytest.fixture(scope="module")
def log(plant):
    return arm_log(plant, duration=1.0)


@pytest.fixture
def csv_log(tmp_path, log):
    return write_csv(tmp_path / "log.csv", *log)


def test_a_csv_log_reads_back_exactly_and_says_what_it_read(csv_log, log, plant):
    t, x, u, info = load_log(csv_log, plant)
    for got, expected in zip((t, x, u), log, strict=True):
        np.testing.assert_array_equal(got, expected)
    assert info == {
        "signals": "recorded",
        "arrays": ["q:J1", "v:J1", "q:J2", "v:J2", "u:J1", "u:J2"],
        "description": "the recorded columns q:J1, v:J1, q:J2, v:J2, u:J1, u:J2",
        "at_rest": [],
        "samples": 1000,
        "duration": pytest.approx(0.999),
        "sample_period": pytest.approx(1e-3),
    }


def rewrite(path, header=None, rows=None, text=None):
    if text is None:
        lines = path.read_text().splitlines()
        header = lines[0] if header is None else header
        rows = lines[1:] if rows is None else rows
        text = "\n".join([header, *rows]) + "\n"
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


@pytest.mark.parametrize(
    "header, message",
    [
        (
            "time",
            r"lacks the columns \['q:J1', 'v:J1', 'q:J2', 'v:J2', 'u:J1', 'u:J2'\] \(needed: "
            r"time, q:<joint> and v:<joint> of every 1-dof joint, u:<joint> of every actuator\)$",
        ),
        (
            "time,q:J1,q:J2,v:J1,v:J2,u:J1,u:J1",
            r"columns named more than once: 'u:J1' \(columns 6, 7\)$",
        ),
        (
            "time,q:J1,q:J2,v:J1,v:J2,u:J1,time",
            r"columns named more than once: 'time' \(columns 1, 7\)",
        ),
        (
            "time,q:J1,q:J2,v:J1,v:J2,u:J1,x",
            r"column 'x' is not time, q:<joint>, v:<joint> or u:<joint>",
        ),
        ("time,q:J1,q:J2,v:J1,v:J2,u:J1,", r"the header's column 7 has no name"),
        ("time,q:J1,q:J2,v:J1,v:J2,u:J1,u:J9", r"column 'u:J9': no actuator drives a joint 'J9'"),
        ("t,q:J1,q:J2,v:J1,v:J2,u:J1,u:J2", r"column 't' is not time, q:<joint>"),
    ],
)
def test_every_column_the_plant_needs_is_there_once(csv_log, plant, header, message):
    rewrite(csv_log, header=header)
    with pytest.raises(ValueError, match=re.escape(f"log {str(csv_log)!r}") + ".*" + message):
        load_log(csv_log, plant)


@pytest.mark.parametrize("dropped", ["u:J2", "v:J1", "q:J2", "time"])
def test_a_missing_column_is_an_error_not_zeros(tmp_path, log, plant, dropped):
    names = ARM_HEADER.split(",")
    keep = [i for i, n in enumerate(names) if n != dropped]
    rows = np.column_stack(log[:1] + (log[1], log[2]))[:, keep]
    path = tmp_path / "log.csv"
    np.savetxt(path, rows, delimiter=",", header=",".join(names[i] for i in keep), comments="")
    with pytest.raises(ValueError, match=re.escape(f"lacks the columns ['{dropped}']")):
        load_log(path, plant)


@pytest.mark.parametrize(
    "content, message",
    [
        ("", r"log '.*' is empty$"),
        ("\n  \n", r"log '.*' is empty$"),
        (ARM_HEADER + "\n", r"log '.*' has a header and no rows of data$"),
        (
            ARM_HEADER + "\n0,1,2,3,4,5,6\n0.001,1,2,3\n",
            r"log '.*': line 3 has 4 cells, the header has 7$",
        ),
        (
            ARM_HEADER + "\n0,1,2,3,4,5,6\n0.001,1,2,abc,4,5,6\n",
            r"log '.*': line 3, column 'v:J1': 'abc' is not a number$",
        ),
        (
            ARM_HEADER + "\n0,1,2,3,4,5,6\n0.001,1,2,,4,5,6\n",
            r"log '.*': line 3, column 'v:J1': '' is not a number$",
        ),
        (bytes(range(256)) * 4, r"log '.*' is not a text CSV file \(a NUL byte at byte 0\)"),
        (b"\x89PNG\r\n\x1a\n" + b"\xff" * 40, r"log '.*' is not UTF-8 text \(byte 0 is 0x89\)"),
        (ARM_HEADER + '\n0,"1\n', r"log '.*': line 2: unexpected end of data$"),
    ],
)
def test_broken_csv_files_are_one_line_errors(csv_log, plant, content, message):
    rewrite(csv_log, text=content)
    with pytest.raises(ValueError, match=message) as error:
        load_log(csv_log, plant)
    assert "\n" not in str(error.value)


def test_a_byte_order_mark_and_a_trailing_blank_line_are_fine(csv_log, plant, log):
    rewrite(csv_log, text=b"\xef\xbb\xbf" + csv_log.read_bytes() + b"\n\n")
    np.testing.assert_array_equal(load_log(csv_log, plant)[0], log[0])


def with_time(path, log, t):
    return write_csv(path, t, log[1], log[2])


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda t: np.arange(len(t), dtype=float),
            r"time holds whole numbers a step of 1 apart \(0, 1, \.\.\., 999\): they look like "
            r"sample indices \(or milliseconds\), not seconds; give the time stamps in seconds$",
        ),
        (lambda t: 1000 * t, r"look like sample indices \(or milliseconds\)"),
        (
            lambda t: 1e9 * t,
            r"time must be in seconds, sampled every 1e-05 s to 1 s; its median sample period "
            r"is 1e\+06 s: are the stamps in ms, us or ns\?$",
        ),
        (
            lambda t: 1e-6 * t,
            r"its median sample period is 1e-09 s: are they in seconds\?$",
        ),
        (
            lambda t: np.where(t > 0.5, t + 5.0, t),
            r"time jumps by 5.001 s from line 502 \(t = 0.5\) to line 503 \(t = 5.501\), more "
            r"than 1 s \(the median period is 0.001 s\): a log must be one recording without "
            r"pauses$",
        ),
        (
            lambda t: np.where(np.arange(len(t)) == 10, t[9], t),
            r"time must increase; line 12 \(t = 0.009\) is not after line 11 \(t = 0.009\)$",
        ),
        (
            lambda t: np.where(np.arange(len(t)) == 10, np.nan, t),
            r"time must be finite; line 12 is nan$",
        ),
        (lambda t: t[:1], r"has 1 sample\(s\): a log needs at least 2$"),
    ],
)
def test_time_must_be_plausible_seconds(tmp_path, log, plant, change, message):
    t = change(log[0])
    n = len(t)
    path = write_csv(tmp_path / "log.csv", t, log[1][:n], log[2][:n])
    with pytest.raises(ValueError, match=re.escape(f"log {str(path)!r}") + ".*" + message):
        load_log(path, plant)


def test_the_plausible_rates_are_the_documented_ones(tmp_path, log, plant):
    assert (MIN_SAMPLE_PERIOD, MAX_SAMPLE_PERIOD) == (1e-5, 1.0)
    for period in (MIN_SAMPLE_PERIOD, 0.5):  # the fastest and a slow plausible log
        t = period * np.arange(len(log[0])) + 0.25
        assert load_log(with_time(tmp_path / "log.csv", log, t), plant)[3][
            "sample_period"
        ] == pytest.approx(period)


def test_lost_samples_are_kept_as_nan_for_the_analysis_to_judge(csv_log, plant):
    lines = csv_log.read_text().splitlines()
    lines[5] = ",".join(lines[5].split(",")[:1] + ["nan"] * 6)
    rewrite(csv_log, text="\n".join(lines) + "\n")
    assert np.isnan(load_log(csv_log, plant)[1][4]).all()


# --- npz ------------------------------------------------------------------------------


def sensed_npz(path, log, **drop):
    t, x, u = log
    extra = {
        "q_measured": x[:, :2] + 1e-3,
        "v_measured": x[:, 2:] + 1e-3,
        "actuation_measured": u + 1e-3,
    }
    for name in drop:
        extra.pop(name)
    return write_npz(path, t, x, u, **extra)


def test_an_npz_log_of_simulate_with_sensing_reads_the_measured_signals(tmp_path, log, plant):
    path = sensed_npz(tmp_path / "log.npz", log)
    t, x, u, info = load_log(path, plant)
    np.testing.assert_array_equal(x, log[1] + 1e-3)
    np.testing.assert_array_equal(u, log[2] + 1e-3)
    assert info["signals"] == "measured"
    assert info["arrays"] == ["q_measured", "v_measured", "actuation_measured"]
    assert info["description"] == "the measured signals q_measured, v_measured, actuation_measured"
    for signals in ("auto", "measured"):
        assert load_log(path, plant, signals=signals)[3]["signals"] == "measured"
    t, x, u, info = load_log(path, plant, signals="true")
    np.testing.assert_array_equal(x, log[1])
    np.testing.assert_array_equal(u, log[2])
    assert info["description"] == (
        "the true state q, v and commanded_actuation (not the measured signals)"
    )


def test_an_npz_log_without_sensing(tmp_path, log, plant):
    path = write_npz(tmp_path / "log.npz", *log)
    info = load_log(path, plant)[3]
    assert info["signals"] == "true"
    assert info["description"] == "q, v and commanded_actuation (the log holds no measured signals)"
    with pytest.raises(
        ValueError,
        match=r"log '.*' lacks the measured signals \['q_measured', 'v_measured', "
        r"'actuation_measured'\] \(drake-fdi simulate writes .* with sensing\); read the "
        r"true state instead with signals='true' \(--true-state\)$",
    ):
        load_log(path, plant, signals="measured")


def test_an_npz_log_with_part_of_the_measured_signals_is_refused(tmp_path, log, plant):
    path = sensed_npz(tmp_path / "log.npz", log, v_measured=None)
    with pytest.raises(
        ValueError,
        match=r"lacks the measured signals \['v_measured'\] beside \['q_measured', "
        r"'actuation_measured'\]; read the true state instead with signals='true' "
        r"\(--true-state\)$",
    ):
        load_log(path, plant)
    assert load_log(path, plant, signals="true")[3]["signals"] == "true"


def npz_with(path, log, **changes):
    t, x, u = log
    arrays = {"time": t, "q": x[:, :2], "v": x[:, 2:], "commanded_actuation": u}
    arrays.update(changes)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"commanded_actuation": None},
            r"lacks the arrays \['commanded_actuation'\] \(expected time, q, v, "
            r"commanded_actuation, or the measured signals\)$",
        ),
        (
            {"v": np.zeros((1000, 3))},
            r"v must have shape \(1000, 2\) for this plant .*got \(1000, 3\)",
        ),
        ({"q": np.zeros((999, 2))}, r"q must have shape \(1000, 2\) .*got \(999, 2\)"),
        ({"time": np.zeros((1000, 1))}, r"time must be a 1-D array, got shape \(1000, 1\)"),
        ({"q": np.array([["a", "b"]] * 1000)}, r"array 'q' must be numeric, got <U1"),
        (
            {"metadata": np.array(json.dumps({"position_names": ["shoulder", "elbow"]}))},
            r"was recorded for the positions \['shoulder', 'elbow'\]; the plant has "
            r"\['J1', 'J2'\]: a log of another robot\?$",
        ),
        ({"time": np.arange(1000.0)}, r"look like sample indices"),
    ],
)
def test_npz_contents_are_checked(tmp_path, log, plant, changes, message):
    path = npz_with(tmp_path / "log.npz", log, **changes)
    with pytest.raises(ValueError, match=re.escape(f"log {str(path)!r}") + ".*" + message):
        load_log(path, plant)


@pytest.mark.parametrize("damage", ["truncated", "crc", "empty", "garbage", "npy"])
def test_a_truncated_or_corrupt_npz_is_a_one_line_error(tmp_path, log, plant, damage):
    path = write_npz(tmp_path / "log.npz", *log)
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "crc":
        with zipfile.ZipFile(path) as archive:
            offset = archive.getinfo("v.npy").header_offset + 200
        path.write_bytes(data[:offset] + bytes(16) + data[offset + 16 :])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "garbage":
        path.write_bytes(bytes(range(256)) * 16)
    else:
        np.save(tmp_path / "a.npy", log[0])
        (tmp_path / "a.npy").replace(path)
    expected = {
        "crc": rf"log {re.escape(repr(str(path)))} is corrupt: its member 'v.npy' fails its "
        "CRC check$",
    }.get(
        damage,
        rf"log {re.escape(repr(str(path)))} is not a readable .npz archive \(empty, truncated "
        r"or corrupt\?\): File is not a zip file$",
    )
    with pytest.raises(ValueError, match=expected):
        load_log(path, plant)


# --- at rest ----------------------------------------------------------------------------

FINGER = """
  <link name="finger"><inertial><mass value="0.1"/>
    <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="finger_joint" type="prismatic"><parent link="link2"/><child link="finger"/>
    <origin xyz="1.0 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.04"/></joint>
</robot>"""


@pytest.fixture(scope="module")
def gripper_plant(tmp_path_factory):
    path = tmp_path_factory.mktemp("robot") / "arm_with_finger.urdf"
    path.write_text(two_link_arm_urdf().read_text().replace("</robot>", FINGER))
    return plant_from_urdf(path)


def test_an_unactuated_joint_left_out_is_taken_at_rest_only_when_asked(csv_log, gripper_plant, log):
    assert gripper_plant.num_actuators() == 2 and gripper_plant.num_positions() == 3
    with pytest.raises(
        ValueError,
        match=r"lacks the columns \['q:finger_joint', 'v:finger_joint'\] .*; joints without "
        r"an actuator may be taken at rest instead \(at_rest, or --at-rest JOINT\): "
        r"\['finger_joint'\]$",
    ):
        load_log(csv_log, gripper_plant)
    t, x, u, info = load_log(csv_log, gripper_plant, at_rest=("finger_joint",))
    assert info["at_rest"] == ["finger_joint"]
    assert info["description"].endswith("; taken at rest: finger_joint")
    finger = gripper_plant.GetJointByName("finger_joint")
    assert np.all(x[:, finger.position_start()] == 0.0)
    assert np.all(x[:, 3 + finger.velocity_start()] == 0.0)
    np.testing.assert_array_equal(u, log[2])


@pytest.mark.parametrize(
    "at_rest, error, message",
    [
        (("J1",), ValueError, r"at_rest: joint 'J1' is actuated: the log must hold its q:, v: "),
        (("nope",), ValueError, r"at_rest: no 1-dof joint 'nope' in the plant; joints: \["),
        ("finger_joint", TypeError, r"at_rest must be a sequence of joint names"),
        ((1,), TypeError, r"at_rest must be a sequence of joint names"),
    ],
)
def test_at_rest_names_unactuated_joints_the_log_leaves_out(
    csv_log, gripper_plant, at_rest, error, message
):
    with pytest.raises(error, match=message):
        load_log(csv_log, gripper_plant, at_rest=at_rest)


def test_at_rest_for_a_joint_in_the_log_or_an_npz_is_refused(tmp_path, gripper_plant, plant, log):
    t, x, u = log
    path = tmp_path / "log.csv"
    rows = np.column_stack([t, x, u, np.zeros(len(t)), np.zeros(len(t))])
    np.savetxt(
        path, rows, delimiter=",", header=ARM_HEADER + ",q:finger_joint,v:finger_joint", comments=""
    )
    assert load_log(path, gripper_plant)[3]["at_rest"] == []
    with pytest.raises(
        ValueError,
        match=r"at_rest: joint 'finger_joint' is in log '.*' \(columns \['q:finger_joint', "
        r"'v:finger_joint'\]\)$",
    ):
        load_log(path, gripper_plant, at_rest=("finger_joint",))
    with pytest.raises(ValueError, match=r"at_rest \['J1'\]: an .npz log holds every joint"):
        load_log(write_npz(tmp_path / "log.npz", *log), plant, at_rest=("J1",))


# --- the Python API's arguments ---------------------------------------------------------


def test_the_arguments_are_named(csv_log, plant, tmp_path):
    with pytest.raises(TypeError, match=r"path must be a file path \(str or os.PathLike\), got 3"):
        load_log(3, plant)
    with pytest.raises(ValueError, match=r"plant must be a MultibodyPlant, got str"):
        load_log(csv_log, "arm")
    with pytest.raises(ValueError, match=r"signals must be one of \('auto', 'measured', 'true'\)"):
        load_log(csv_log, plant, signals="measure")
    with pytest.raises(
        ValueError,
        match=r"signals='true': log '.*' is a CSV log, with one set of signals \(its q:, v: and "
        r"u: columns\); the true state is in .npz logs of drake-fdi simulate$",
    ):
        load_log(csv_log, plant, signals="true")
    with pytest.raises(ValueError, match=r"log '.*nowhere.csv' is not a file$"):
        load_log(tmp_path / "nowhere.csv", plant)
    (tmp_path / "log.txt").write_text("x")
    with pytest.raises(
        ValueError,
        match=r"log '.*log.txt': expected a .npz or .csv file or a ROS 2 bag \(a rosbag2 "
        r"folder or a .mcap file\), got '.txt'$",
    ):
        load_log(tmp_path / "log.txt", plant)


# --- the commands -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_log(plant):
    return arm_log(plant, duration=6.0)


def test_identify_says_which_signals_it_read(tmp_path, long_log, capsys):
    path = sensed_npz(tmp_path / "log.npz", long_log)
    assert main(["identify", str(path), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == (
        f"read {path}: the measured signals q_measured, v_measured, actuation_measured "
        "(6000 samples, 5.999 s, every 0.001 s)"
    )
    assert main(["identify", str(path), "--true-state", "--out", str(tmp_path / "b")]) == 0
    assert capsys.readouterr().out.splitlines()[0] == (
        f"read {path}: the true state q, v and commanded_actuation (not the measured signals) "
        "(6000 samples, 5.999 s, every 0.001 s)"
    )


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--true-state"], "--true-state: log '{log}' is a CSV log, with one set of signals"),
        (["--at-rest", "J1"], "--at-rest: joint 'J1' is actuated"),
        ([], "log '{log}': time holds whole numbers a step of 1 apart"),
    ],
)
def test_log_errors_on_the_command_line_are_one_line(tmp_path, log, capsys, extra, message):
    t = np.arange(len(log[0]), dtype=float) if not extra else log[0]
    path = write_csv(tmp_path / "log.csv", t, log[1], log[2])
    for command in ("identify", "analyze"):
        assert main([command, str(path), *extra, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("drake-fdi: error: " + message.format(log=path)), err
        assert err.count("\n") == 1
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())
