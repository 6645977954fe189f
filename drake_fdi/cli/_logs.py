"""What ``drake-fdi identify`` and ``drake-fdi analyze`` share: the log and robot options."""

from __future__ import annotations

import json
from pathlib import Path

from drake_fdi.cli._common import CliError

__all__ = [
    "LOG_HELP",
    "add_log_arguments",
    "describe_log",
    "friction_model",
    "load_model",
    "log_error",
    "read_log",
    "robot",
    "robot_name",
]

LOG_HELP = """\
logs: DIR/log.npz as `drake-fdi simulate` writes it, or a CSV file.
  .npz: arrays time, q, v, commanded_actuation (the true state and the command) and, when
  simulated with sensing, q_measured, v_measured, actuation_measured (what a robot
  measures). The measured signals are read when the log has them; --true-state reads q, v,
  commanded_actuation instead. The command says which it read.
  .csv: UTF-8 text, a header naming the columns time, q:<joint>, v:<joint> (every 1-dof
  joint of the robot) and u:<joint> (every actuator, by the joint it drives), each exactly
  once, in any order; a number in every cell (nan for a lost sample). A joint without an
  actuator that the CSV leaves out (a gripper's finger) is an error, unless --at-rest
  JOINT takes it at rest at its default position.
  time: seconds, increasing, a median sample period of 1e-5 s to 1 s and no gap over 1 s
  (sample indices 0, 1, 2, ... are refused).
robot: the paper's 2-link arm by default, or --urdf FILE (visuals ignored; the root link
welded to the world, or --base LINK; one actuator per joint when the URDF has none).
friction (the prior model): paper (F_C = F_V = 1), none (no friction), or a JSON file
{"kind": "coulomb_viscous"|"sigmoid"|"corrected", ...} as a model file's "friction".
"""


def add_log_arguments(parser) -> None:
    parser.add_argument("log", metavar="LOG", help="the log (.npz or .csv)")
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


def read_log(path, plant, args):
    """(t, x, u, info) of a log as --true-state and --at-rest say; CliError otherwise."""
    from drake_fdi.logs import load_log

    try:
        return load_log(
            path,
            plant,
            signals="true" if args.true_state else "auto",
            at_rest=tuple(args.at_rest),
        )
    except ValueError as e:
        message = str(e)
        for name, flag in (("at_rest", "--at-rest"), ("signals='true'", "--true-state")):
            if message.startswith(name):  # the Python keyword -> the flag the user typed
                message = flag + message[len(name) :]
        raise CliError(message) from None


def describe_log(path, info) -> str:
    """The line that says what a command read of a log."""
    return (
        f"read {path}: {info['description']} ({info['samples']} samples, "
        f"{info['duration']:.4g} s, every {info['sample_period']:.3g} s)"
    )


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
