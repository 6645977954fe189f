"""What ``drake-fdi identify`` and ``drake-fdi analyze`` share: the log and robot options."""

from __future__ import annotations

import json
from pathlib import Path

from drake_fdi.cli._common import CliError

__all__ = ["LOG_HELP", "add_log_arguments", "friction_model", "robot"]

LOG_HELP = """\
logs: DIR/log.npz as `drake-fdi simulate` writes it (time, q, v, commanded_actuation), or a
CSV file whose header names the columns: time, q:<joint>, v:<joint>, u:<joint> (the plant's
joint names; u:<joint> is the actuator driving that joint). Joints the CSV leaves out are
taken at rest.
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
        data = json.loads(Path(text).read_text())
        return friction_from_dict(data.get("friction", data)).for_plant(plant)
    except (OSError, ValueError) as e:
        raise CliError(f"--friction {text!r}: {e}") from None
