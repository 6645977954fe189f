"""``drake-fdi convert``: a log in another format — a ROS 2 bag, or CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

from drake_fdi.cli._common import CliError, number
from drake_fdi.cli._logs import (
    LOG_HELP,
    add_bag_arguments,
    check_bag_flags,
    check_log_path,
    describe_log,
    read_log,
    robot,
)

__all__ = ["add_parser", "run"]

NAME = "convert"

EPILOG = """\
OUT: a folder (a rosbag2: metadata.yaml and its storage, MCAP by default or sqlite3 with
--storage sqlite3), a file ending in .mcap (one MCAP file), or a file ending in .csv (the
CSV log drake-fdi reads: time, q:<joint>, v:<joint>, u:<joint>). OUT must not exist; it
appears whole or not at all.
A bag holds one sensor_msgs/msg/JointState message per sample on --out-topic: every
1-dof joint of the robot by name (but those LOG leaves out, --at-rest), its position and
velocity, and as effort the actuation u of its actuator (N m; 0 for a joint without
one); header stamps and receive times are the log's time in ns (a bag read keeps its
first stamp).
--start S --end E: only the samples with S <= t < E (the log's time as read: a bag's
t = 0 s at its first message).
"""


def add_parser(sub) -> None:
    """Adds the ``convert`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    p = sub.add_parser(
        NAME,
        help="write a log as a ROS 2 bag (MCAP or sqlite3) or as CSV",
        description="Reads any log drake-fdi reads (npz, CSV, ROS 2 bag) and writes it as "
        "a rosbag2 of JointState messages, a single .mcap file, or a CSV log.",
        epilog=EPILOG + "\n" + LOG_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="the log (.npz, .csv, or a ROS 2 bag)")
    p.add_argument("output", metavar="OUT", help="the new bag (folder or .mcap) or .csv file")
    p.add_argument("--urdf", metavar="FILE", help="the robot (default: the paper's arm)")
    p.add_argument("--base", metavar="LINK", help="the link welded to the world")
    p.add_argument("--true-state", action="store_true", help="an .npz log's true signals")
    p.add_argument(
        "--at-rest",
        action="append",
        default=[],
        metavar="JOINT",
        help="a joint without an actuator that the log leaves out: take it at rest",
    )
    p.add_argument(
        "--storage",
        default="mcap",
        metavar="mcap|sqlite3",
        help="a bag folder's storage (default mcap)",
    )
    p.add_argument("--out-topic", default="/joint_states", metavar="NAME", help="the bag's topic")
    p.add_argument("--start", default=None, metavar="S", help="only samples with t >= S (s)")
    p.add_argument("--end", default=None, metavar="E", help="only samples with t < E (s)")
    add_bag_arguments(p)


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or input file.

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    from drake_fdi.logs import STORAGES

    if args.storage not in STORAGES:
        raise CliError(f"--storage must be one of {', '.join(STORAGES)}, got {args.storage!r}")
    start = None if args.start is None else number("--start", args.start)
    end = None if args.end is None else number("--end", args.end)
    if start is not None and end is not None and not end > start:
        raise CliError(f"--end must be after --start ({args.start}), got {args.end!r}")
    if not args.out_topic.startswith("/"):
        raise CliError(
            f"--out-topic must be a topic name such as /joint_states, got {args.out_topic!r}"
        )
    check_log_path("LOG", args.log)
    check_bag_flags(args, [args.log])
    out = Path(args.output)
    if out.exists() or out.is_symlink():
        raise CliError(f"OUT {args.output!r} exists: convert writes a new file or bag")
    if not out.parent.is_dir():
        raise CliError(f"OUT {args.output!r}: its folder {str(out.parent)!r} does not exist")
    csv = out.suffix.lower() == ".csv"
    if out.suffix.lower() == ".mcap" and args.storage != "mcap":
        raise CliError(f"--storage {args.storage}: OUT {args.output!r} is a single MCAP file")
    if csv and args.storage != "mcap":
        raise CliError(f"--storage is for bags; OUT {args.output!r} is a CSV file")
    _convert(args, out, start=start, end=end, csv=csv)


def _convert(args, out: Path, *, start, end, csv: bool) -> None:
    import numpy as np

    from drake_fdi.logs import write_bag

    plant, _ = robot(args)
    t, x, u, info = read_log(args.log, plant, args)
    keep = np.ones(len(t), dtype=bool)
    if start is not None:
        keep &= t >= start
    if end is not None:
        keep &= t < end
    if keep.sum() < 2:
        raise CliError(
            f"--start/--end keep {int(keep.sum())} of the log's samples ({t[0]:.6g} s to "
            f"{t[-1]:.6g} s): a log needs at least 2"
        )
    t, x, u = t[keep], x[keep], u[keep]
    print(describe_log(args.log, info))
    if start is not None or end is not None:
        print(f"kept {len(t)} samples, t = {t[0]:.6g} s to {t[-1]:.6g} s")
    try:
        if csv:
            _write_csv(out, t, x, u, plant)
            what = "a CSV log"
        else:
            write_bag(
                out,
                t,
                x,
                u,
                plant,
                storage=args.storage,
                topic=args.out_topic,
                joint_order=[j for j in _plant_joints(plant) if j not in info["at_rest"]],
                start_ns=info.get("stamp0", 0),
            )
            what = (
                "one MCAP file"
                if out.suffix.lower() == ".mcap"
                else f"a rosbag2 ({args.storage} storage)"
            )
    except ValueError as e:
        raise CliError(f"OUT {str(out)!r}: {e}") from None
    joints = ", ".join(j for j in _plant_joints(plant) if csv or j not in info["at_rest"])
    print(
        f"wrote {out}: {what}, {len(t)} samples"
        + ("" if csv else f" as {args.out_topic} JointState messages")
        + f"; joints {joints}"
    )


def _plant_joints(plant) -> dict:
    """{name: joint} of the plant's 1-dof joints (the names of a CSV's columns)."""
    from drake_fdi.logs import _csv_joints

    return _csv_joints(plant, "OUT")


def _write_csv(path, t, x, u, plant) -> None:
    """Writes (t, x, u) of ``plant`` as the CSV log :func:`~drake_fdi.logs.load_log`
    reads (every 1-dof joint's q: and v:, every actuator's u:), whole or not at all.

    Args:
        path: the new ``.csv`` file.
        t: (N,) s.
        x: (N, nq + nv).
        u: (N, nu).
        plant: the finalized MultibodyPlant of the log.
    """
    import io

    import numpy as np

    from drake_fdi._outputs import write_atomically
    from drake_fdi._plant import actuator_joint_names

    joints = _plant_joints(plant)
    nq = plant.num_positions()
    columns = [np.asarray(t, dtype=float)]
    header = ["time"]
    for kind in ("q", "v"):
        for name, joint in joints.items():
            index = joint.position_start() if kind == "q" else nq + joint.velocity_start()
            header.append(f"{kind}:{name}")
            columns.append(x[:, index])
    for a, name in enumerate(actuator_joint_names(plant)):
        header.append(f"u:{name}")
        columns.append(u[:, a])
    text = io.StringIO()
    np.savetxt(text, np.column_stack(columns), delimiter=",", fmt="%.17g")
    try:
        write_atomically(path, ",".join(header) + "\n" + text.getvalue())
    except OSError as e:
        raise ValueError(f"cannot write {str(path)!r}: {e.strerror or e}") from None
