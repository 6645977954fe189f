"""ROS 2 bags (issue 29): JointState bags read as logs and written from logs — round
trips, the joint mapping, the effort's units, the stamps, and a one-line error for each
bag that cannot be read as asked."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from synthetic_logs import arm_log, arm_plant_from_urdf, write_csv

from drake_fdi.cli import main
from drake_fdi.logs import BagOptions, load_log, write_bag, write_joint_states

pytest.importorskip("rosbags", reason='the bag tests need rosbags: pip install ".[test]"')
from rosbags.rosbag2 import Reader, StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(
    os.environ.get("DRAKE_FDI_PANDA_DATA", ROOT.parent / "shared" / "data" / "franka_panda_gaz2019")
)
TYPES = get_typestore(Stores.ROS2_HUMBLE)
JOINT_STATE = "sensor_msgs/msg/JointState"
EPOCH = 1_750_000_000_000_000_000  # ns: stamps as a robot's clock gives them
URDF = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"


@pytest.fixture(scope="module")
def plant():
    return arm_plant_from_urdf()


@pytest.fixture(scope="module")
def log(plant):
    return arm_log(plant, duration=1.0)


@pytest.fixture
def csv_log(tmp_path, log):
    return write_csv(tmp_path / "log.csv", *log)


def joint_state(ns, names, position=(), velocity=(), effort=()):
    """A JointState message object of rosbags' own types (serialized by rosbags)."""
    js = TYPES.types[JOINT_STATE]
    header = TYPES.types["std_msgs/msg/Header"]
    stamp = TYPES.types["builtin_interfaces/msg/Time"]
    return js(
        header=header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="base"),
        name=list(names),
        position=np.asarray(position, dtype=float),
        velocity=np.asarray(velocity, dtype=float),
        effort=np.asarray(effort, dtype=float),
    )


def raw_bag(path, messages, *, storage="mcap"):
    """A bag written with rosbags' serializer (not drake_fdi's): ``messages`` are
    (topic, message type, message, receive time ns)."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        connections = {}
        for topic, msgtype, message, receive in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=TYPES)
            writer.write(connections[topic], receive, TYPES.serialize_cdr(message, msgtype))
    return path


def arm_messages(log, *, names=("J1", "J2"), stamps=None, velocity=True):
    """The arm log as rosbags JointState messages on /joint_states."""
    t, x, u = log
    receive = EPOCH + np.round(t * 1e9).astype(np.int64)
    stamps = receive if stamps is None else stamps
    column = {"J1": 0, "J2": 1}
    out = []
    for k, (ns, received) in enumerate(zip(stamps.tolist(), receive.tolist(), strict=True)):
        c = [column[n] for n in names]
        message = joint_state(
            ns, names, x[k, c], x[k, [2 + i for i in c]] if velocity else (), u[k, c]
        )
        out.append(("/joint_states", JOINT_STATE, message, received))
    return out


def refusal(path, plant, **options) -> str:
    """The one-line ValueError of ``load_log(path, plant, **options)``."""
    with pytest.raises(ValueError) as error:
        load_log(path, plant, **options)
    return str(error.value)


def cli(capsys, *argv):
    status = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


# --- round trips ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, storage", [("bag", "mcap"), ("bag", "sqlite3"), ("one.mcap", "mcap")]
)
def test_a_csv_log_through_a_bag_reads_back_equal(tmp_path, csv_log, plant, name, storage):
    t, x, u, _ = load_log(csv_log, plant)
    bag = write_bag(tmp_path / name, t, x, u, plant, storage=storage, start_ns=EPOCH)
    assert (bag / "metadata.yaml").is_file() if name == "bag" else bag.is_file()
    tb, xb, ub, info = load_log(bag, plant)
    np.testing.assert_allclose(tb, t - t[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(xb, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ub, u, rtol=0, atol=1e-12)
    assert info["samples"] == 1000 and info["signals"] == "recorded"
    if storage == "sqlite3":  # its storage file alone reads the same
        np.testing.assert_array_equal(load_log(bag / "bag.db3", plant)[1], xb)
    assert info["arrays"] == [
        "/joint_states.position",
        "/joint_states.velocity",
        "/joint_states.effort",
    ]
    assert info["mapping"][0] == (
        f"topic /joint_states (sensor_msgs/msg/JointState, 1000 messages); time: header.stamp, "
        f"t = 0 s at the first message ({EPOCH // 10**9}.000000000 s)"
    )


def test_drake_fdis_serializer_matches_rosbags(tmp_path, log, plant):
    """The bag drake_fdi writes decodes with rosbags' own deserializer to the same values,
    and a bag rosbags serializes reads with drake_fdi's decoder to the log."""
    t, x, u = log
    bag = write_bag(tmp_path / "ours", t, x, u, plant)
    with Reader(bag) as reader:
        raw = [data for _, _, data in reader.messages()]
    message = TYPES.deserialize_cdr(raw[500], JOINT_STATE)
    assert list(message.name) == ["J1", "J2"]
    np.testing.assert_array_equal(message.position, x[500, :2])
    np.testing.assert_array_equal(message.velocity, x[500, 2:])
    np.testing.assert_array_equal(message.effort, u[500])
    theirs = raw_bag(tmp_path / "theirs", arm_messages(log))
    tb, xb, ub, _ = load_log(theirs, plant)
    np.testing.assert_array_equal(xb, x)
    np.testing.assert_array_equal(ub, u)


def test_a_failed_write_leaves_no_bag(tmp_path, log, plant, monkeypatch):
    import drake_fdi._rosbag as rosbag

    written = rosbag._write_messages

    def fail_halfway(writer, connection, names, stamps, fields):
        half = [None if f is None else f[:300] for f in fields]
        written(writer, connection, names, stamps[:300], half)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rosbag, "_write_messages", fail_halfway)
    for name in ("bag", "one.mcap"):
        with pytest.raises(ValueError) as error:
            write_bag(tmp_path / name, *log, plant)
        assert str(error.value) == (
            f"cannot write the bag {str(tmp_path / name)!r}: No space left on device"
        )
    assert sorted(tmp_path.iterdir()) == []  # nor its temporary folder


def test_joints_in_another_order_are_mapped_by_name(tmp_path, log, plant):
    t, x, u = log
    bag = write_bag(tmp_path / "bag", t, x, u, plant, joint_order=["J2", "J1"])
    with Reader(bag) as reader:
        first = next(iter(reader.messages()))[2]
    assert list(TYPES.deserialize_cdr(first, JOINT_STATE).name) == ["J2", "J1"]
    _, xb, ub, info = load_log(bag, plant)
    np.testing.assert_array_equal(xb, x)
    np.testing.assert_array_equal(ub, u)
    assert info["mapping"][1] == "joints by name: the messages' J2, J1 -> the plant's J1, J2"


def test_the_joint_order_may_change_between_messages(tmp_path, log, plant):
    messages = arm_messages(log)
    swapped = arm_messages(log, names=("J2", "J1"))
    mixed = [swapped[k] if k % 3 == 0 else messages[k] for k in range(len(messages))]
    _, xb, ub, info = load_log(raw_bag(tmp_path / "bag", mixed), plant)
    np.testing.assert_array_equal(xb, log[1])
    np.testing.assert_array_equal(ub, log[2])
    assert info["mapping"][1].endswith("; the joints' order changes between messages")


def test_mcap_chunks_parsed_with_numpy_equal_rosbags_own_reading(tmp_path, log, plant, monkeypatch):
    """The MCAP fast path (chunks as numpy rows) and rosbags' iterator read the same; so
    do chunks whose messages differ in size (frame ids of two lengths: walked record by
    record)."""
    import drake_fdi._rosbag as rosbag

    t, x, u = log
    uniform = write_bag(tmp_path / "uniform", t, x, u, plant, start_ns=EPOCH)
    messages = arm_messages(log)
    for k in range(0, len(messages), 2):
        messages[k][2].header.frame_id = "world_frame"
    mixed = raw_bag(tmp_path / "mixed", messages)
    used = []
    blocks = rosbag._mcap_blocks
    monkeypatch.setattr(rosbag, "_mcap_blocks", lambda *a: used.append(1) or blocks(*a))
    fast = [load_log(bag, plant)[:3] for bag in (uniform, mixed)]
    assert len(used) == 2
    monkeypatch.setattr(rosbag, "_mcap_storages", lambda reader: None)
    slow = [load_log(bag, plant)[:3] for bag in (uniform, mixed)]
    for a, b in zip(fast, slow, strict=True):
        for got, expected, exact in zip(a, b, log, strict=True):
            np.testing.assert_array_equal(got, expected)
            np.testing.assert_allclose(got, exact - (exact[0] if got.ndim == 1 else 0), atol=1e-12)


# --- what the user says: effort, stamps, velocity, command topic ------------------------


def test_motor_currents_are_scaled_by_the_torque_constants(tmp_path, log, plant):
    t, x, u = log
    k = np.array([2.5, 0.4])  # N m/A, gear included
    bag = write_bag(tmp_path / "bag", t, x, u / k, plant)
    _, _, current, _ = load_log(bag, plant)
    np.testing.assert_allclose(current, u / k, rtol=1e-15)  # the default: torque, as is
    options = BagOptions(effort="current", torque_constant=(2.5, 0.4))
    _, _, ub, info = load_log(bag, plant, bag=options)
    np.testing.assert_allclose(ub, u, rtol=1e-14)
    assert info["mapping"][-1] == (
        "effort: motor current (A) from /joint_states's effort, times the torque constants "
        "(N m/A, gear included) J1 2.5, J2 0.4 = u"
    )


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(effort="current"), "torque_constant: effort='current' needs the torque constant"),
        (
            dict(effort="current", torque_constant=(1.0,)),
            "torque_constant must have one value per actuator of the plant (2), got 1",
        ),
        (dict(torque_constant=(1.0, 2.0)), "torque_constant is for effort='current'"),
        (dict(effort="amps"), "effort must be one of ('torque', 'current'), got 'amps'"),
        (dict(stamps="bag"), "stamps must be one of ('header', 'receive'), got 'bag'"),
        (
            dict(topic="joint_states"),
            "topic must be a topic name such as '/joint_states', got 'joint_states'",
        ),
        (dict(velocity_window=4), "velocity_window must be an odd integer >= 1, got 4"),
    ],
)
def test_bad_options_are_refused_by_name(tmp_path, log, plant, options, message):
    bag = write_bag(tmp_path / "bag", *log, plant)
    assert refusal(bag, plant, bag=BagOptions(**options)).startswith(message)


def test_receive_times_instead_of_header_stamps(tmp_path, log, plant):
    t = log[0]
    stamps = EPOCH + np.round(t * 1e9).astype(np.int64)
    late = stamps + 250_000 + (np.arange(len(t)) % 7) * 10_000  # received 0.25-0.31 ms later
    messages = [
        (topic, kind, m, int(r))
        for (topic, kind, m, _), r in zip(arm_messages(log), late, strict=True)
    ]
    bag = raw_bag(tmp_path / "bag", messages)
    th, *_ = load_log(bag, plant)
    tr, _, _, info = load_log(bag, plant, bag=BagOptions(stamps="receive"))
    np.testing.assert_allclose(th, (stamps - stamps[0]) / 1e9, atol=1e-12)
    np.testing.assert_allclose(tr, (late - late[0]) / 1e9, atol=1e-12)
    assert not np.allclose(th, tr, atol=1e-6, rtol=0)
    assert "time: the recorder's receive time (not header.stamp)" in info["mapping"][0]


def test_the_command_topic_gives_the_actuation(tmp_path, log, plant):
    t, x, u = log
    measured = u * 0.9  # what the joints felt; the command is u
    bag = write_joint_states(
        tmp_path / "bag", t, ["J1", "J2"], x[:, :2], x[:, 2:], measured, command=u,
        command_topic="/effort_command", start_ns=EPOCH,
    )  # fmt: skip
    _, _, ub, _ = load_log(bag, plant)
    np.testing.assert_allclose(ub, measured)
    _, xb, ub, info = load_log(bag, plant, bag=BagOptions(command_topic="/effort_command"))
    np.testing.assert_array_equal(ub, u)
    np.testing.assert_array_equal(xb, x)
    assert info["arrays"][-1] == "/effort_command.effort"
    assert (
        "from /effort_command's effort (the latest command at or before each state)"
        in (info["mapping"][-1])
    )


def test_messages_without_velocity_are_refused_or_differenced(tmp_path, log, plant):
    t, x, u = log
    bag = write_bag(tmp_path / "bag", t, x, u, plant, velocity=False)
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r}: /joint_states message 0 has no velocity; to difference the "
        "positions instead, give velocity='difference' (--velocity-from-positions)"
    )
    _, xb, _, info = load_log(bag, plant, bag=BagOptions(velocity="difference"))
    error = np.abs(xb[:, 2:] - x[:, 2:])
    assert error[5:-5].max() < 2e-5  # smooth motion at 1 kHz: the moving average's bias
    assert error.max() < 5e-3
    np.testing.assert_array_equal(xb[:, :2], x[:, :2])
    assert info["mapping"][2] == (
        "velocity: differenced from the positions (numpy.gradient over the stamps, then a "
        "centred moving average of 5 samples)"
    )


# --- bags that cannot be read as asked: one line each ------------------------------------


def test_a_missing_topic_lists_the_bags_joint_state_topics(tmp_path, log, plant):
    t, x, u = log
    bag = write_joint_states(
        tmp_path / "bag", t, ["J1", "J2"], x[:, :2], x[:, 2:], u, topic="/franka/joint_states"
    )
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r} has no topic '/joint_states' (topic, --topic); its "
        "sensor_msgs/msg/JointState topics: ['/franka/joint_states'] (all its topics: "
        "['/franka/joint_states'])"
    )
    _, xb, _, _ = load_log(bag, plant, bag=BagOptions(topic="/franka/joint_states"))
    np.testing.assert_array_equal(xb, x)


def test_another_message_type_on_the_topic_is_refused(tmp_path, plant):
    array = TYPES.types["std_msgs/msg/Float64MultiArray"]
    layout = TYPES.types["std_msgs/msg/MultiArrayLayout"]
    message = array(layout=layout(dim=[], data_offset=0), data=np.ones(4))
    messages = [("/joint_states", "std_msgs/msg/Float64MultiArray", message, k) for k in range(3)]
    bag = raw_bag(tmp_path / "bag", messages)
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r}: topic '/joint_states' holds std_msgs/msg/Float64MultiArray "
        "messages, not sensor_msgs/msg/JointState; its sensor_msgs/msg/JointState topics: none"
    )


def test_unknown_or_missing_joint_names_list_both_sides(tmp_path, log, plant):
    t, x, u = log
    bag = write_joint_states(tmp_path / "bag", t, ["J1", "elbow"], x[:, :2], x[:, 2:], u)
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r}: /joint_states message 0: its joint names do not match the "
        "plant's (not joints of the plant: ['elbow']; the plant's joints not in the message: "
        "['J2']); the message names ['J1', 'elbow'], the plant's 1-dof joints are ['J1', "
        "'J2']; a joint the messages leave out may be held at rest (at_rest, --at-rest JOINT)"
    )


def test_duplicated_stamps_are_dropped_when_equal_refused_when_not(tmp_path, log, plant):
    messages = arm_messages(log)
    repeated = messages[:300] + [messages[299]] * 2 + messages[300:]
    _, xb, ub, info = load_log(raw_bag(tmp_path / "same", repeated), plant)
    np.testing.assert_array_equal(xb, log[1])
    np.testing.assert_array_equal(ub, log[2])
    assert info["samples"] == 1000
    assert info["mapping"][1] == "dropped 2 repeated messages (the same stamp and values)"
    t, x, u = log
    ns = EPOCH + round(t[299] * 1e9)
    changed = joint_state(ns, ("J1", "J2"), x[299, :2] + 0.1, x[299, 2:], u[299])
    other = ("/joint_states", JOINT_STATE, changed, ns)
    bag = raw_bag(tmp_path / "other", messages[:300] + [other] + messages[300:])
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r}: /joint_states messages 299 and 300 have the same stamp "
        f"({ns // 10**9}.{ns % 10**9:09d} s) and different values: which did the robot measure?"
    )


def test_stamps_that_go_back_are_refused_naming_the_message(tmp_path, log, plant):
    t = log[0]
    stamps = EPOCH + np.round(t * 1e9).astype(np.int64)
    stamps[600] = stamps[598]  # a clock step back
    bag = raw_bag(tmp_path / "bag", arm_messages(log, stamps=stamps))
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r}: time must increase; message 600 (t = 0.598) is not after "
        "message 599 (t = 0.599)"
    )


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_truncated_bag_is_refused_in_one_line(tmp_path, log, plant, storage):
    bag = write_bag(tmp_path / "bag", *log, plant, storage=storage)
    (data,) = [f for f in bag.iterdir() if f.suffix in (".mcap", ".db3")]
    os.truncate(data, data.stat().st_size // 2)
    message = refusal(bag, plant)
    expected = {
        "mcap": "ReaderError: File end magic is invalid.",
        "sqlite3": f"ReaderError: Cannot open database {data}: database disk image is malformed",
    }[storage]
    assert message == (
        f"bag {str(bag)!r} cannot be opened as a rosbag2 (truncated or corrupt?): {expected}"
    )


def test_a_bag_with_fewer_messages_than_its_index_says_is_truncated(tmp_path, log, plant):
    import sqlite3

    bag = write_bag(tmp_path / "bag", *log, plant, storage="sqlite3")
    with sqlite3.connect(bag / "bag.db3") as db:
        db.execute("DELETE FROM messages WHERE id > 600")
    assert refusal(bag, plant) == (
        f"bag {str(bag)!r} is truncated: its index says 1000 messages on /joint_states, its "
        "storage holds 600"
    )


def test_a_folder_without_metadata_and_bag_options_for_a_csv(tmp_path, csv_log, plant):
    assert refusal(tmp_path, plant) == f"log {str(tmp_path)!r} is not a file"
    assert refusal(csv_log, plant, bag=BagOptions()).startswith(
        f"bag: log {str(csv_log)!r} is not a ROS 2 bag"
    )


def test_without_rosbags_one_line_says_what_to_install(tmp_path, log, plant, monkeypatch):
    bag = write_bag(tmp_path / "bag", *log, plant)
    for name in [m for m in sys.modules if m == "rosbags" or m.startswith("rosbags.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "rosbags", None)  # import rosbags -> ImportError
    assert refusal(bag, plant) == (
        'reading and writing ROS 2 bags needs rosbags: pip install "drake_fdi[ros]"'
    )


# --- the command line ----------------------------------------------------------------------


def test_convert_writes_bags_and_csv_that_read_back_equal(tmp_path, csv_log, plant, capsys):
    t, x, u, _ = load_log(csv_log, plant)
    for out, extra in (("bag", []), ("db", ["--storage", "sqlite3"]), ("one.mcap", [])):
        status, stdout, err = cli(capsys, "convert", csv_log, tmp_path / out, *extra)
        assert status == 0, err
        _, xb, ub, _ = load_log(tmp_path / out, plant)
        np.testing.assert_array_equal(xb, x)
        np.testing.assert_array_equal(ub, u)
    assert stdout.splitlines()[-1] == (
        f"wrote {tmp_path / 'one.mcap'}: one MCAP file, 1000 samples as /joint_states "
        "JointState messages; joints J1, J2"
    )
    status, stdout, err = cli(
        capsys, "convert", tmp_path / "db", tmp_path / "back.csv", "--start", "0.25"
    )
    assert status == 0, err
    tc, xc, uc, _ = load_log(tmp_path / "back.csv", plant)
    keep = t >= 0.25
    np.testing.assert_allclose(tc, t[keep], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(xc, x[keep])
    np.testing.assert_array_equal(uc, u[keep])
    assert "kept 750 samples, t = 0.25 s to 0.999 s" in stdout


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            "convert {csv} {tmp}/bag --storage zip",
            "--storage must be one of mcap, sqlite3, got 'zip'",
        ),
        ("convert {csv} {csv}", "OUT '{csv}' exists: convert writes a new file or bag"),
        (
            "convert {csv} {tmp}/b --topic /js",
            "--topic is for ROS 2 bags (a rosbag2 folder or a .mcap file); '{csv}' is not one",
        ),
        (
            "convert {bag} {tmp}/c.csv --effort current",
            "--effort current needs --torque-constant K1,K2,... (N m/A per actuator, gear "
            "ratio included)",
        ),
        (
            "convert {bag} {tmp}/c.csv --effort current --torque-constant 1,x",
            "--torque-constant must be numbers separated by commas (N m/A), got '1,x'",
        ),
        (
            "convert {bag} {tmp}/c.csv --effort current --torque-constant 1,2,3",
            "--torque-constant must have one value per actuator of the plant (2), got 3",
        ),
        (
            "convert {bag} {tmp}/c.csv --topic /js",
            "bag '{bag}' has no topic '/js' (topic, --topic); its sensor_msgs/msg/JointState "
            "topics: ['/joint_states'] (all its topics: ['/joint_states'])",
        ),
        (
            "identify {tmp} --out {tmp}/m",
            "LOG '{tmp}' is a folder without metadata.yaml: not a rosbag2",
        ),
        (
            "analyze {bag} --calibrate {tmp} --out {tmp}/a",
            "--calibrate '{tmp}' is a folder without metadata.yaml: not a rosbag2",
        ),
    ],
)
def test_cli_bag_errors_are_one_line(tmp_path, csv_log, log, plant, capsys, argv, message):
    bag = write_bag(tmp_path / "bag0", *log, plant)
    names = {"csv": csv_log, "tmp": tmp_path, "bag": bag}
    status, _, err = cli(capsys, *argv.format(**names).split())
    assert status == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("drake-fdi: error: " + message.format(**names)), err


def test_identify_and_analyze_read_a_bag_folder_and_print_the_mapping(tmp_path, plant, capsys):
    t, x, u = arm_log(plant, duration=6.0)
    bag = write_bag(tmp_path / "nominal", t, x, u, plant, start_ns=EPOCH)
    status, stdout, err = cli(capsys, "identify", bag, "--out", tmp_path / "model")
    assert status == 0, err
    lines = stdout.splitlines()
    assert lines[0] == (
        f"read {bag}: the JointState messages of /joint_states (6000 samples, 5.999 s, "
        "every 0.001 s)"
    )
    assert lines[1:5] == [
        f"  topic /joint_states (sensor_msgs/msg/JointState, 6000 messages); time: "
        f"header.stamp, t = 0 s at the first message ({EPOCH // 10**9}.000000000 s)",
        "  joints by name: the messages' J1, J2 -> the plant's J1, J2",
        "  velocity: the messages' velocity",
        "  effort: joint torque (N m) from /joint_states's effort = u of the actuator of each "
        "joint",
    ]
    status, stdout, err = cli(
        capsys, "analyze", bag, "--model", tmp_path / "model" / "model.json", "--calibrate",
        bag, "--out", tmp_path / "analysis",
    )  # fmt: skip
    assert status == 0, err
    assert stdout.count("  joints by name: the messages' J1, J2 -> the plant's J1, J2") == 2
    assert stdout.splitlines()[-1] == "no fault detected"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "nominal.mcap"]  # untouched


# --- the shared Panda run ------------------------------------------------------------------


def panda():
    """(plant, t, x, u) of the shared Panda run, its fingers at rest, stamps in whole ns."""
    if not (DATA / "time.txt").is_file():
        pytest.skip(f"no Panda data at {DATA} (the shared data folder beside the checkout)")
    sys.path.insert(0, str(ROOT / "examples"))
    import panda_real_data

    sys.path.pop(0)
    if not any((Path(entry) / URDF).is_file() for entry in sys.path):
        pytest.skip("needs example-robot-data's panda.urdf")
    plant, t, x, tau, _ = panda_real_data.panda_log(DATA)
    return plant, np.round(t * 1e9) / 1e9, x, tau


def panda_csv(path, plant, t, x, u):
    names = [f"panda_joint{i}" for i in range(1, 8)]
    q = [plant.GetJointByName(n).position_start() for n in names]
    v = [plant.num_positions() + plant.GetJointByName(n).velocity_start() for n in names]
    header = ",".join(["time"] + [f"{k}:{n}" for k in "qvu" for n in names])
    return write_csv(path, t, x[:, q + v], u, header=header)


FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_panda_run_through_a_bag_reads_back_equal(tmp_path, storage):
    plant, t, x, u = panda()
    csv = panda_csv(tmp_path / "panda.csv", plant, t, x, u)
    tc, xc, uc, _ = load_log(csv, plant, at_rest=FINGERS)
    names = [f"panda_joint{i}" for i in range(1, 8)]
    q = [plant.GetJointByName(n).position_start() for n in names]
    v = [plant.num_positions() + plant.GetJointByName(n).velocity_start() for n in names]
    bag = write_joint_states(
        tmp_path / "bag",
        tc,
        names[::-1],
        xc[:, q[::-1]],
        xc[:, v[::-1]],
        uc[:, ::-1],
        storage=storage,
        start_ns=EPOCH,
    )  # fmt: skip, the joints in reverse order
    tb, xb, ub, info = load_log(bag, plant, at_rest=FINGERS)
    assert info["samples"] == 20544
    np.testing.assert_allclose(tb, tc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xb, xc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ub, uc, rtol=0, atol=1e-12)
    assert info["mapping"][1].endswith(
        "-> the plant's panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, "
        "panda_joint6, panda_joint7; held at rest at their default positions, no actuation "
        "(not in the messages): panda_finger_joint1, panda_finger_joint2"
    )


def drake_fdi(*argv):
    return subprocess.run(
        [sys.executable, "-m", "drake_fdi.cli", *map(str, argv)], capture_output=True, text=True
    )


def panda_cli_csv(path, recording, *, keep=None):
    """A text run's recording as the CSV log of the command line's Panda (``--urdf``:
    nine actuated joints, the fingers at rest with no actuation)."""
    names = list(recording.joint_names) + list(FINGERS)
    keep = slice(None) if keep is None else keep
    t = recording.time[keep]
    zeros = np.zeros((len(t), 2))
    q = np.hstack([recording.position[keep], zeros])
    v = np.hstack([recording.velocity[keep], zeros])
    u = np.hstack([recording.commanded[keep], zeros])
    header = ",".join(["time"] + [f"{k}:{n}" for k in "qvu" for n in names])
    rows = np.column_stack([np.round(t * 1e9) / 1e9, q, v, u])
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.17g")
    return path


@pytest.mark.sim  # the whole pipeline twice on the real run (~20 s)
def test_the_panda_bag_gives_the_csvs_model_detection_and_isolation(tmp_path, capsys):
    """Issue 29's target: the shared Panda run as a bag (played into it with --inject),
    identified on t < 10.5 s and calibrated on 10.5-14 s, detects the 10 % loss of
    efficiency on joint 4 from 14 s when the CSV path does (within 1 ms) and isolates
    panda_joint4-f2."""
    import json

    from drake_fdi.friction import friction_to_dict
    from drake_fdi.player import parse_injection, read_recording

    plant, *_ = panda()
    sys.path.insert(0, str(ROOT / "examples"))
    import panda_real_data

    sys.path.pop(0)
    friction = panda_real_data.panda_log(DATA)[-1]
    (tmp_path / "gaz.json").write_text(json.dumps(friction_to_dict(friction)))
    robot = ["--urdf", panda_real_data.find_panda_urdf(), "--friction", tmp_path / "gaz.json"]
    rest = ["--at-rest", FINGERS[0], "--at-rest", FINGERS[1]]
    inject = "efficiency:joint=3:magnitude=0.1:start=14"
    # the CSV path, written without drake_fdi's bag code
    recording = read_recording(DATA)
    t = recording.time
    csv = {
        "train": panda_cli_csv(tmp_path / "train.csv", recording, keep=t < 10.5),
        "calib": panda_cli_csv(tmp_path / "calib.csv", recording, keep=(t >= 10.5) & (t < 14)),
        "faulty": panda_cli_csv(tmp_path / "faulty.csv", parse_injection(inject).apply(recording)),
    }
    # the bag path: play into bags (MCAP and sqlite3), cut with convert
    for argv in (
        ["play", DATA, "--bag", tmp_path / "nominal", "--storage", "sqlite3"],
        ["play", DATA, "--bag", tmp_path / "faulty.mcap", "--inject", inject],
        ["convert", tmp_path / "nominal", tmp_path / "train", "--end", "10.5", *robot[:2], *rest],
        ["convert", tmp_path / "nominal", tmp_path / "calib.mcap", "--start", "10.5", "--end",
         "14", *robot[:2], *rest],
    ):  # fmt: skip
        status, _, err = cli(capsys, *argv)
        assert status == 0, err
    bag = {"train": tmp_path / "train", "calib": tmp_path / "calib.mcap"}
    bag["faulty"] = tmp_path / "faulty.mcap"
    results = {}
    for name, logs, extra in (("csv", csv, []), ("bag", bag, rest)):
        model = tmp_path / f"model-{name}"
        status, _, err = cli(capsys, "identify", logs["train"], *robot, *extra, "--out", model)
        assert status == 0, err
        status, stdout, err = cli(
            capsys, "analyze", logs["faulty"], "--urdf", robot[1], *extra, "--model",
            model / "model.json", "--calibrate", logs["calib"], "--margin", "1.5", "--out",
            tmp_path / f"analysis-{name}",
        )  # fmt: skip
        assert status == 0, err
        results[name] = (json.loads((model / "model.json").read_text()), stdout.splitlines())
    (csv_model, csv_lines), (bag_model, bag_lines) = results["csv"], results["bag"]
    assert bag_model["bodies"] == csv_model["bodies"]
    verdict = [line for line in bag_lines if line.startswith("fault detected at ")]
    assert len(verdict) == 1, bag_lines
    detected = float(verdict[0].split()[3])
    csv_verdict = next(line for line in csv_lines if line.startswith("fault detected at "))
    assert abs(detected - float(csv_verdict.split()[3])) <= 1e-3
    assert 14.0 < detected < 18.0
    assert "; isolated: panda_joint4-f2 (panda_joint4: loss of efficiency, K = 0.1" in verdict[0]
