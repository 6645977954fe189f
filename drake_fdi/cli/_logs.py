"""What ``drake-fdi identify`` and ``drake-fdi analyze`` share: the log and robot options."""

from __future__ import annotations

import json
from pathlib import Path

from drake_fdi.cli._common import CliError

__all__ = [
    "BAG_FLAGS",
    "BAG_HELP",
    "LOG_HELP",
    "add_bag_arguments",
    "add_log_arguments",
    "bag_options",
    "check_bag_flags",
    "check_log_path",
    "describe_log",
    "input_files",
    "friction_model",
    "load_model",
    "log_error",
    "read_log",
    "robot",
    "robot_name",
]

LOG_HELP = """\
logs: DIR/log.npz as `drake-fdi simulate` writes it, a CSV file, or a ROS 2 bag.
  .npz: arrays time, q, v, commanded_actuation (the true state and the command) and, when
  simulated with sensing, q_measured, v_measured, actuation_measured (what a robot
  measures). The measured signals are read when the log has them; --true-state reads q, v,
  commanded_actuation instead. The command says which it read.
  .csv: UTF-8 text, a header naming the columns time, q:<joint>, v:<joint> (every 1-dof
  joint of the robot) and u:<joint> (every actuator, by the joint it drives), each exactly
  once, in any order; a number in every cell (nan for a lost sample). A joint without an
  actuator that the CSV leaves out (a gripper's finger) is an error, unless --at-rest
  JOINT takes it at rest at its default position.
  bag: a rosbag2 folder (metadata.yaml + .mcap or .db3) or a .mcap file of
  sensor_msgs/msg/JointState messages (--topic), joints mapped by name (see below).
  time: seconds, increasing, a median sample period of 1e-5 s to 1 s and no gap over 1 s
  (sample indices 0, 1, 2, ... are refused).
robot: the paper's 2-link arm by default, or --urdf FILE (visuals ignored; the root link
welded to the world, or --base LINK; one actuator per joint when the URDF has none).
friction (the prior model): paper (F_C = F_V = 1), none (no friction), or a JSON file
{"kind": "coulomb_viscous"|"sigmoid"|"corrected", ...} as a model file's "friction".
"""
#: The flags of a ROS 2 bag, for the commands that read one.
BAG_FLAGS = (
    "--topic",
    "--command-topic",
    "--effort",
    "--torque-constant",
    "--receive-time",
    "--velocity-from-positions",
)
BAG_HELP = """\
ROS 2 bags (LOG a rosbag2 folder or a .mcap file; pip install "drake_fdi[ros]"):
  the JointState messages of --topic (default /joint_states), joints by name onto the
  robot's (every 1-dof joint; one without an actuator may be left out with --at-rest).
  u = each joint's effort: --effort torque (N m, default: franka_ros2's measured link
  torque) or --effort current --torque-constant K1,K2,... (A x N m/A, gear included, one
  per actuator in the robot's order: ur_robot_driver without its torque interface); or
  the effort of --command-topic T (the latest command at or before each state).
  time: header.stamp, or the recorder's receive time with --receive-time; t = 0 s at
  the first message. Messages without velocity are refused; --velocity-from-positions
  differences the positions (numpy.gradient, then a centred 5-sample moving average).
  Every decision is printed.
"""
LOG_HELP += BAG_HELP


def add_log_arguments(parser) -> None:
    parser.add_argument(
        "log", metavar="LOG", help="the log (.npz, .csv, or a ROS 2 bag: folder or .mcap)"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--urdf", metavar="FILE", help="the robot (default: the paper's arm)")
    parser.add_argument("--base", metavar="LINK", help="the link welded to the world")
    parser.add_argument(
        "--window", default="1", metavar="T", help="residual window T (s), default 1"
    )
    parser.add_argument(
        "--true-state",
        action="store_true",
        help="read the true q, v, commanded_actuation of a simulate log, not its measured signals",
    )
    parser.add_argument(
        "--at-rest",
        action="append",
        default=[],
        metavar="JOINT",
        help="a joint without an actuator that a CSV log leaves out: take it at rest "
        "(repeat for more)",
    )
    add_bag_arguments(parser)


def add_bag_arguments(parser) -> None:
    """Adds the flags of a ROS 2 bag (:data:`BAG_FLAGS`) to ``parser``.

    Args:
        parser: a subcommand's ``argparse`` parser.
    """
    group = parser.add_argument_group("ROS 2 bags")
    group.add_argument(
        "--topic", default=None, metavar="NAME", help="the JointState topic (/joint_states)"
    )
    group.add_argument(
        "--command-topic",
        default=None,
        metavar="NAME",
        help="a JointState topic whose effort is the commanded actuation u",
    )
    group.add_argument(
        "--effort",
        default=None,
        metavar="torque|current",
        help="what effort holds: torque (N m, default) or current (A, --torque-constant)",
    )
    group.add_argument(
        "--torque-constant",
        default=None,
        metavar="K1,K2,...",
        help="with --effort current: N m/A per actuator (gear included)",
    )
    group.add_argument(
        "--receive-time",
        action="store_true",
        help="time from the recorder's receive times, not header.stamp",
    )
    group.add_argument(
        "--velocity-from-positions",
        action="store_true",
        help="difference the positions (numpy.gradient, 5-sample moving average)",
    )


def _bag_flags_given(args) -> list[str]:
    given = []
    for flag in BAG_FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if value not in (None, False):
            given.append(flag)
    return given


def check_log_path(flag: str, path) -> None:
    """CliError unless ``path`` is a log file or a ROS 2 bag (a rosbag2 folder).

    Args:
        flag: what the error names (``"LOG"``, ``"--calibrate"``).
        path: the path the user gave.
    """
    p = Path(path)
    if p.is_file():
        return
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return
        raise CliError(
            f"{flag} {str(path)!r} is a folder without metadata.yaml: not a rosbag2 (a log "
            "is a file, or a ROS 2 bag folder; `ros2 bag reindex` writes the metadata of a "
            "recording that was cut off)"
        )
    raise CliError(f"{flag} {str(path)!r} is not a file")


def input_files(path) -> list:
    """The files a command reads of a log: the file, or a bag folder's files."""
    p = Path(path)
    return sorted(f for f in p.iterdir() if f.is_file()) if p.is_dir() else [p]


def check_bag_flags(args, paths) -> None:
    """CliError when bag flags are given and none of ``paths`` is a ROS 2 bag.

    Args:
        args: the parsed command line.
        paths: the logs the command reads.
    """
    from drake_fdi.logs import is_bag

    given = _bag_flags_given(args)
    if given and not any(p is not None and is_bag(p) for p in paths):
        raise CliError(
            f"{given[0]} is for ROS 2 bags (a rosbag2 folder or a .mcap file); "
            f"{', '.join(repr(str(p)) for p in paths if p is not None)} is not one"
        )


def bag_options(args, path):
    """The :class:`~drake_fdi.logs.BagOptions` of the command line for ``path``, or
    None when ``path`` is not a bag; CliError for a bad flag.

    Args:
        args: the parsed command line (with :func:`add_bag_arguments`' flags).
        path: the log to read.
    """
    from drake_fdi.logs import EFFORTS, BagOptions, is_bag

    if not is_bag(path):
        return None
    effort = args.effort or "torque"
    if effort not in EFFORTS:
        raise CliError(f"--effort must be one of {', '.join(EFFORTS)}, got {args.effort!r}")
    constants = None
    if args.torque_constant is not None:
        if effort != "current":
            raise CliError("--torque-constant is for --effort current (A -> N m)")
        try:
            constants = tuple(float(k) for k in args.torque_constant.split(","))
        except ValueError:
            raise CliError(
                f"--torque-constant must be numbers separated by commas (N m/A), got "
                f"{args.torque_constant!r}"
            ) from None
    elif effort == "current":
        raise CliError(
            "--effort current needs --torque-constant K1,K2,... (N m/A per actuator, gear "
            "ratio included)"
        )
    options = BagOptions(
        topic=args.topic or "/joint_states",
        command_topic=args.command_topic,
        effort=effort,
        torque_constant=constants,
        stamps="receive" if args.receive_time else "header",
        velocity="difference" if args.velocity_from_positions else "measured",
    )
    try:
        options.validate()
    except ValueError as e:
        raise CliError(_flagged(str(e))) from None
    return options


#: The Python names of errors -> the flags the user typed.
_FLAGS = (
    ("at_rest", "--at-rest"),
    ("signals='true'", "--true-state"),
    ("command_topic", "--command-topic"),
    ("torque_constant", "--torque-constant"),
    ("topic", "--topic"),
)


def _flagged(message: str) -> str:
    for name, flag in _FLAGS:
        if message.startswith(name):  # the Python keyword -> the flag the user typed
            return flag + message[len(name) :]
    return message


def read_log(path, plant, args):
    """(t, x, u, info) of a log as --true-state and --at-rest say; CliError otherwise."""
    from drake_fdi.logs import load_log

    try:
        return load_log(
            path,
            plant,
            signals="true" if args.true_state else "auto",
            at_rest=tuple(args.at_rest),
            bag=bag_options(args, path),
        )
    except ValueError as e:
        raise CliError(_flagged(str(e))) from None


def describe_log(path, info) -> str:
    """The line that says what a command read of a log (and, of a bag, one line per
    mapping decision below it)."""
    line = (
        f"read {path}: {info['description']} ({info['samples']} samples, "
        f"{info['duration']:.4g} s, every {info['sample_period']:.3g} s)"
    )
    return "\n".join([line] + [f"  {m}" for m in info.get("mapping", [])])


def log_error(flag: str, path, error: ValueError) -> CliError:
    """A ValueError of an analysis of a log, naming the file when it is about its arrays."""
    message = str(error)
    if message.startswith(("t must", "x must", "u must", "t, x and u")):
        message = f"{flag} {str(path)!r}: {message}"
    return CliError(message)


def robot_name(args) -> str:
    return "the paper's arm" if args.urdf is None else f"--urdf {args.urdf!r}"


def load_model(path, plant, args):
    """The EnergyModel of a model file for the robot; CliError naming the file and what is
    wrong with it (a missing key, bodies of another robot, ...)."""
    from drake_fdi.model import EnergyModel

    where = f"--model {str(path)!r}"
    try:
        return EnergyModel.load(path, plant)
    except KeyError as e:
        raise CliError(
            f"{where}: no key {e.args[0]!r} where the model's data needs one (a model file "
            "is what drake-fdi identify writes: format, bodies, friction)"
        ) from None
    except (ValueError, TypeError, AttributeError) as e:
        message = " ".join(str(e).split()).replace(f"the model file {str(path)!r}", "it")
        message = message.removeprefix(f"model file {str(path)!r}: ")
        if message.startswith("model data has no "):
            key = message.removeprefix("model data has no ")
            message = (
                f"no key {key} where the model's data needs one (a model file is what "
                "drake-fdi identify writes: format, bodies, friction)"
            )
        if message.startswith("model bodies do not match"):
            _, _, listing = message.partition(": ")
            message = f"its bodies do not match the robot's ({robot_name(args)}): {listing}"
        raise CliError(f"{where}: {message}") from None


def robot(args):
    from drake_fdi.logs import plant_from_urdf

    if args.urdf is None:
        from drake_fdi.arm import two_link_arm_urdf

        return plant_from_urdf(two_link_arm_urdf()), True
    try:
        return plant_from_urdf(args.urdf, base=args.base), False
    except ValueError as e:
        raise CliError(f"--urdf: {e}") from None


def friction_model(text, plant, *, is_arm: bool):
    from drake_fdi.arm import PAPER_FRICTION
    from drake_fdi.friction import CoulombViscousFriction, friction_from_dict

    if text is None:
        text = "paper" if is_arm else None
    if text is None:
        raise CliError(
            "--friction: give the prior friction of this robot (paper, none or FILE.json)"
        )
    if text == "paper":
        return PAPER_FRICTION.for_plant(plant)
    if text == "none":
        return CoulombViscousFriction(0.0, 0.0).for_plant(plant)
    try:
        data = json.loads(Path(text).read_text(encoding="utf-8"))
    except OSError as e:
        raise CliError(f"--friction {text!r}: cannot read it: {e.strerror or e}") from None
    except ValueError as e:
        raise CliError(f"--friction {text!r}: not JSON: {e}") from None
    if not isinstance(data, dict):
        raise CliError(
            f"--friction {text!r}: must hold a JSON object (a friction model, or a model "
            f"file with one under 'friction'), got {type(data).__name__}"
        )
    try:
        return friction_from_dict(data.get("friction", data)).for_plant(plant)
    except KeyError as e:
        raise CliError(f"--friction {text!r}: no key {e.args[0]!r}") from None
    except (ValueError, TypeError, AttributeError) as e:
        raise CliError(f"--friction {text!r}: {' '.join(str(e).split())}") from None
