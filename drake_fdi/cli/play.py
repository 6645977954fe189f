"""``drake-fdi play``: a recorded log published as a robot's LCM status stream."""

from __future__ import annotations

import argparse
import gc
import signal
from pathlib import Path

from drake_fdi.cli._common import CliError, number

__all__ = ["add_parser", "run"]

NAME = "play"

EPILOG = """\
LOG: an .npz or CSV log of the robot (--urdf; as drake-fdi analyze reads it), or a folder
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
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help="the log (.npz, .csv, or a text-run folder)")
    p.add_argument("--lcm-url", required=True, metavar="URL", help="the LCM to publish on")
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
    rate = None if args.rate == "max" else number("--rate", args.rate, low=0, high=1e6)
    utime_start = number("--utime-start", args.utime_start, integer=True)
    if args.lcm_url.startswith("file:") and not (
        "mode=w" in args.lcm_url or "mode=a" in args.lcm_url
    ):
        raise CliError(
            f"--lcm-url {args.lcm_url!r}: play writes; an LCM log URL needs ?mode=w (or ?mode=a)"
        )
    try:
        check_lcm_url(args.lcm_url, flag="--lcm-url")
    except ValueError as e:
        raise CliError(str(e)) from None
    log = Path(args.log)
    if not log.exists():
        raise CliError(f"LOG {args.log!r} does not exist")
    _play(args, log, rate=rate, utime_start=utime_start)


def _play(args, log, *, rate, utime_start) -> None:
    from drake_fdi.lcm_messages import open_lcm
    from drake_fdi.player import parse_injection, play, read_recording

    plant = None
    if not log.is_dir():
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
        )
    except ValueError as e:
        message = str(e)
        for name, flag in (("joint_map", "--joints"), ("at_rest", "--at-rest")):
            if message.startswith(name):
                message = flag + message[len(name) :]
        raise CliError(message) from None
    print(f"read {recording.source}")
    if args.inject is not None:
        fault = parse_injection(args.inject, recording.joint_names)
        if fault.start >= recording.time[-1]:
            raise CliError(
                f"--inject {args.inject!r}: start = {fault.start:g} s is after the log's end "
                f"({recording.time[-1]:g} s)"
            )
        recording = fault.apply(recording)
        print(f"injecting {fault.describe(recording.joint_names)}")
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
    stopped = f" (stopped by {stop[0]})" if stop else ""
    late = "" if rate is None else f"; at most {1e3 * result['max_late']:.3g} ms behind its timing"
    print(
        f"published {result['messages']} messages ({result['duration']:.4g} s of the log) in "
        f"{result['wall']:.3g} s{late}{stopped}"
    )
