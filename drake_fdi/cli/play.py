"""``drake-fdi play``: a recorded log published as a robot's LCM status stream, or
written into a ROS 2 bag."""

from __future__ import annotations

import argparse
import gc
import signal
from pathlib import Path

from drake_fdi.cli._common import CliError, number
from drake_fdi.cli._logs import BAG_HELP, add_bag_arguments, bag_options, check_bag_flags

__all__ = ["add_parser", "run"]

NAME = "play"

EPILOG = """\
LOG: an .npz or CSV log or a ROS 2 bag of the robot (--urdf; as drake-fdi analyze reads
it: --topic and the other bag flags below), or a folder
with time.txt, positions.txt, velocity.txt and torques.txt (7 joints, a run in plain
text such as the shared Panda run: its torques, the joints' measured torques, go into
both torque fields of the message).
--inject KIND:joint=J:magnitude=K[:start=S][:end=E]: after S s (the log's time) the
*commanded* torque of joint J (0-based, or its name) becomes what a faulty actuator needs
to deliver the recorded torque tau: efficiency: tau / (1 - K) (it delivers 1 - K of its
command); resistance: tau + K sgn(v). The motion and the measured torque stay as they were.
utime: --utime-start (us) + the log's time in us.
URLs: file:///PATH.lcmlog?mode=w (an LCM log: drake-fdi monitor --lcm-url file:///PATH
reads it), memq:// (one process), udpm://GROUP:PORT?ttl=N (a network).
--bag OUT instead of --lcm-url: the messages written into a new ROS 2 bag (a folder,
MCAP or --storage sqlite3, or a .mcap file) as sensor_msgs/msg/JointState on --out-topic
(default /joint_states): names, positions, velocities and as effort the commanded torque
(with --inject, the injected one: what drake-fdi analyze reads as u); with
--out-command-topic T the commanded torque goes there and --out-topic's effort is the
measured torque (read it back with --command-topic T). Stamps: --utime-start + the log's
time; written as fast as possible (--rate is for LCM).
"""


def add_parser(sub) -> None:
    """Adds the ``play`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    p = sub.add_parser(
        NAME,
        help="publish a recorded log as a robot's LCM status messages",
        description="Publishes a log as lcmt_panda_status or lcmt_iiwa_status messages at "
        "its own timing (or as fast as possible), optionally with a fault injected.",
        epilog=EPILOG + "\n" + BAG_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log", metavar="LOG", help="the log (.npz, .csv, a ROS 2 bag, or a text-run folder)"
    )
    p.add_argument("--lcm-url", default=None, metavar="URL", help="the LCM to publish on")
    p.add_argument(
        "--bag", default=None, metavar="OUT", help="write a ROS 2 bag instead (folder or .mcap)"
    )
    p.add_argument("--storage", default="mcap", metavar="mcap|sqlite3", help="--bag's storage")
    p.add_argument(
        "--out-topic", default="/joint_states", metavar="NAME", help="--bag's JointState topic"
    )
    p.add_argument(
        "--out-command-topic",
        default=None,
        metavar="NAME",
        help="--bag: the commanded torque on this topic, the measured on --out-topic",
    )
    p.add_argument("--message", default="panda", metavar="panda|iiwa", help="default panda")
    p.add_argument(
        "--channel", default=None, metavar="NAME", help="default PANDA_STATUS / IIWA_STATUS"
    )
    p.add_argument("--rate", default="1", metavar="R|max", help="play speed (default 1), or max")
    p.add_argument("--inject", default=None, metavar="FAULT", help="a fault to inject (below)")
    p.add_argument("--utime-start", default="0", metavar="US", help="utime of t = 0 (us)")
    p.add_argument("--urdf", metavar="FILE", help="the robot of an .npz/CSV log")
    p.add_argument("--base", metavar="LINK", help="the link welded to the world")
    p.add_argument("--joints", default=None, metavar="J1,J2,...", help="message joint order")
    p.add_argument("--true-state", action="store_true", help="an .npz log's true signals")
    p.add_argument("--at-rest", action="append", default=[], metavar="JOINT")
    add_bag_arguments(p)


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or input file (or LCM URL).

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    from drake_fdi.lcm_messages import STATUS_FORMATS, check_lcm_url

    if args.message not in STATUS_FORMATS:
        raise CliError(
            f"--message must be one of {', '.join(STATUS_FORMATS)}, got {args.message!r}"
        )
    # a bound on every wait: at 0.01x a log plays 100 times its length
    rate = (
        None
        if args.rate == "max"
        else number("--rate", args.rate, low=0.01, high=1e6, low_open=False)
    )
    # utime is int64 microseconds: 2^62 leaves room for any log's length after it
    utime_start = number(
        "--utime-start", args.utime_start, integer=True, low=0, high=2**62, low_open=False
    )
    if (args.lcm_url is None) == (args.bag is None):
        raise CliError("give --lcm-url URL (publish on LCM) or --bag OUT (write a ROS 2 bag)")
    if args.bag is not None:
        _check_bag_output(args)
    elif args.lcm_url.startswith("file:") and not (
        "mode=w" in args.lcm_url or "mode=a" in args.lcm_url
    ):
        raise CliError(
            f"--lcm-url {args.lcm_url!r}: play writes; an LCM log URL needs ?mode=w (or ?mode=a)"
        )
    if args.lcm_url is not None:
        try:
            check_lcm_url(args.lcm_url, flag="--lcm-url")
        except ValueError as e:
            raise CliError(str(e)) from None
    log = Path(args.log)
    if not log.exists():
        raise CliError(f"LOG {args.log!r} does not exist")
    _check_not_input(args, log)
    check_bag_flags(args, [log])
    _play(args, log, rate=rate, utime_start=utime_start)


def _check_not_input(args, log: Path) -> None:
    """CliError when the output (an LCM log file, or the bag) is the input or one of its
    files: a command never overwrites its input."""
    from drake_fdi.lcm_messages import lcm_log_path

    out = lcm_log_path(args.lcm_url) if args.lcm_url is not None else args.bag
    if not out:
        return
    inputs = [log, *(p for p in log.rglob("*") if p.is_file())] if log.is_dir() else [log]
    target = Path(out).resolve()
    for path in inputs:
        if path.resolve() == target or target in path.resolve().parents:
            flag = "--lcm-url" if args.lcm_url is not None else "--bag"
            raise CliError(
                f"{flag} {args.lcm_url or args.bag!r} would overwrite LOG's "
                f"{str(path)!r}: play never overwrites its input"
            )


def _check_bag_output(args) -> None:
    """CliError for a --bag OUT that cannot be written (before anything is read)."""
    from drake_fdi.logs import STORAGES

    out = Path(args.bag)
    if args.storage not in STORAGES:
        raise CliError(f"--storage must be one of {', '.join(STORAGES)}, got {args.storage!r}")
    if out.exists() or out.is_symlink():
        raise CliError(f"--bag {args.bag!r} exists: play writes a new bag")
    if not out.parent.is_dir():
        raise CliError(f"--bag {args.bag!r}: its folder {str(out.parent)!r} does not exist")
    if out.suffix.lower() == ".mcap" and args.storage != "mcap":
        raise CliError(f"--storage {args.storage}: --bag {args.bag!r} is a single MCAP file")
    for flag, topic in (
        ("--out-topic", args.out_topic),
        ("--out-command-topic", args.out_command_topic),
    ):
        if topic is not None and not topic.startswith("/"):
            raise CliError(f"{flag} must be a topic name such as /joint_states, got {topic!r}")
    if args.out_command_topic == args.out_topic:
        raise CliError(
            f"--out-command-topic must be another topic than --out-topic ({args.out_topic})"
        )


def _play(args, log, *, rate, utime_start) -> None:
    from drake_fdi.logs import is_bag
    from drake_fdi.player import parse_injection, read_recording

    plant = None
    if not log.is_dir() or is_bag(log):
        from drake_fdi.cli._logs import robot

        plant, _ = robot(args)
    joints = None if args.joints is None else [j.strip() for j in args.joints.split(",")]
    try:
        recording = read_recording(
            log,
            plant=plant,
            message=args.message,
            joint_map=joints,
            signals="true" if args.true_state else "auto",
            at_rest=tuple(args.at_rest),
            bag=bag_options(args, log),
        )
    except ValueError as e:
        message = str(e)
        for name, flag in (
            ("joint_map", "--joints"),
            ("at_rest", "--at-rest"),
            ("topic", "--topic"),
        ):
            if message.startswith(name):
                message = flag + message[len(name) :]
        raise CliError(message) from None
    print(f"read {recording.source}")
    for line in recording.notes:
        print(f"  {line}")
    if args.inject is not None:
        fault = parse_injection(args.inject, recording.joint_names)
        if fault.start >= recording.time[-1]:
            raise CliError(
                f"--inject {args.inject!r}: start = {fault.start:g} s is after the log's end "
                f"({recording.time[-1]:g} s)"
            )
        recording = fault.apply(recording)
        print(f"injecting {fault.describe(recording.joint_names)}")
    if args.bag is not None:
        _write_bag(args, recording, utime_start=utime_start)
        return
    _publish(args, recording, rate=rate, utime_start=utime_start)


def _write_bag(args, recording, *, utime_start) -> None:
    from drake_fdi.player import write_recording_bag

    try:
        result = write_recording_bag(
            recording,
            args.bag,
            storage=args.storage,
            topic=args.out_topic,
            command_topic=args.out_command_topic,
            start_ns=1000 * utime_start,
        )
    except ValueError as e:
        raise CliError(f"--bag {args.bag!r}: {e}") from None
    if args.out_command_topic:
        effort = (
            f"{args.out_topic}'s effort = the measured torque, {args.out_command_topic}'s = "
            "the commanded torque"
        )
    else:
        effort = "effort = the commanded torque"
    print(
        f"wrote {result['messages']} messages ({result['duration']:.4g} s) into {args.bag} as "
        f"{args.out_topic} JointState (joints {', '.join(recording.joint_names)}; {effort})"
    )


def _publish(args, recording, *, rate, utime_start) -> None:
    from drake_fdi.lcm_messages import open_lcm
    from drake_fdi.player import play

    stop = []

    def on_signal(number_, _frame):
        stop.append(signal.Signals(number_).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    channel = args.channel
    lcm = open_lcm(args.lcm_url, flag="--lcm-url")
    speed = "as fast as possible" if rate is None else f"at {rate:g}x its timing"
    print(
        f"playing {len(recording.time)} messages ({recording.duration:.4g} s) on "
        f"{channel or args.message.upper() + '_STATUS'} ({args.lcm_url}) {speed}",
        flush=True,
    )
    try:
        result = play(
            recording,
            lcm,
            channel=channel,
            message=args.message,
            rate=rate,
            utime_start=utime_start,
            stop=lambda: bool(stop),
        )
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        del lcm  # closes an LCM log file
        gc.collect()
    _check_written(args.lcm_url, result["messages"])
    stopped = f" (stopped by {stop[0]})" if stop else ""
    late = "" if rate is None else f"; at most {1e3 * result['max_late']:.3g} ms behind its timing"
    print(
        f"published {result['messages']} messages ({result['duration']:.4g} s of the log) in "
        f"{result['wall']:.3g} s{late}{stopped}"
    )


def _check_written(url: str, published: int) -> None:
    """CliError (and the partial file removed) when an LCM log holds fewer events than
    were published: LCM drops what it cannot write (a full disk) without a word."""
    from drake_fdi.lcm_messages import count_lcm_log_events, lcm_log_path

    path = lcm_log_path(url)
    if path is None or "mode=w" not in url:
        return
    try:
        written = count_lcm_log_events(path)
    except OSError as e:
        written, reason = 0, f" ({e.strerror or e})"
    else:
        reason = " (is the disk full?)"
    if written < published:
        Path(path).unlink(missing_ok=True)
        raise CliError(
            f"--lcm-url {url!r}: the LCM log holds {written} of the {published} messages "
            f"published{reason}; removed it (outputs are whole or absent)"
        )
