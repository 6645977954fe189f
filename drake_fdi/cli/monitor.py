"""``drake-fdi monitor``: the monitor on a running robot's LCM status stream."""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import time
from pathlib import Path

from drake_fdi.cli._common import CliError, command_line, number
from drake_fdi.cli._logs import friction_model, load_model, robot

__all__ = ["add_parser", "run"]

NAME = "monitor"

EPILOG = """\
what it prints: one line per change of verdict (t = robot time in the run: fault
detected at ...; isolating; then isolated: PATTERN (..., K = ...)) and notes on the
stream (lost messages, discarded ones, restarts, silence, a backlog).
what it publishes (--publish CHANNEL): drake.lcmt_drake_signal at --publish-rate and at
each change of verdict, coord = time, detected, detection_time, status (0 no fault,
1 isolating, 2 isolated, 3 unknown), valid, fault_energy, residual, threshold, stale,
backlog, samples, dropped, discarded, run, isolated:<pattern>..., magnitude:<pattern>...
what it writes into --out DIR (as it goes; a kill -9 loses at most the last second):
log.csv (the samples, for drake-fdi analyze ... --skip-invalid), verdicts.jsonl (every
event), session.json; on stop (Ctrl-C, SIGTERM, --exit-when-silent, --duration)
diagnosis.json.
URLs: udpm://239.255.76.67:7667?ttl=0 (a robot's network), memq:// (one process),
file:///PATH.lcmlog (an LCM log, e.g. of drake-fdi play).
"""


def add_parser(sub) -> None:
    """Adds the ``monitor`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    p = sub.add_parser(
        NAME,
        help="watch a robot's LCM status stream: live detection and isolation",
        description="Subscribes to a robot's status messages (lcmt_panda_status or "
        "lcmt_iiwa_status), runs the monitor of drake-fdi analyze on them as they come, "
        "prints each change of verdict, publishes the verdict and records the samples.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--lcm-url", required=True, metavar="URL", help="the LCM to listen on")
    p.add_argument("--message", default="panda", metavar="panda|iiwa", help="default panda")
    p.add_argument(
        "--channel", default=None, metavar="NAME", help="default PANDA_STATUS / IIWA_STATUS"
    )
    p.add_argument(
        "--torque",
        default="commanded",
        metavar="commanded|measured|commanded+gravity",
        help="which torque of the message is u (default commanded; +gravity: add the "
        "model's G(q), for drivers that compensate gravity themselves)",
    )
    p.add_argument(
        "--joints",
        default=None,
        metavar="J1,J2,...",
        help="the plant's joints in the message's order (default: by name, else the "
        "actuators' order)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="the record's folder (new)")
    p.add_argument("--urdf", metavar="FILE", help="the robot (default: the paper's arm)")
    p.add_argument("--base", metavar="LINK", help="the link welded to the world")
    p.add_argument("--model", metavar="FILE", help="an identified model (model.json)")
    p.add_argument(
        "--friction", default=None, metavar="PRIOR", help="without --model: the friction model"
    )
    p.add_argument(
        "--threshold",
        default=None,
        metavar="TH|FILE.json",
        help="a constant threshold (J, default 0.02) or a calibration file",
    )
    p.add_argument("--window", default="1", metavar="T", help="residual window T (s), default 1")
    p.add_argument("--horizon", default=None, metavar="T_F", help="isolation horizon (s)")
    p.add_argument("--publish", default=None, metavar="CHANNEL", help="publish the verdict")
    p.add_argument("--publish-rate", default="50", metavar="HZ", help="default 50")
    p.add_argument(
        "--period",
        default=None,
        metavar="H",
        help="the robot's sample period (s; default: measured; checked against the "
        "median step of the first 10 messages)",
    )
    p.add_argument(
        "--stale-after", default="0.25", metavar="S", help="silence before stale (s), default 0.25"
    )
    p.add_argument(
        "--exit-when-silent",
        default=None,
        metavar="S",
        help="stop after S s without a message (default: keep listening)",
    )
    p.add_argument("--duration", default=None, metavar="S", help="stop after S s (wall clock)")


def _positive(flag, text):
    return None if text is None else number(flag, text, low=0)


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or input file (or LCM URL).

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    from drake_fdi.lcm_messages import STATUS_FORMATS, TORQUES, check_lcm_url

    window = number("--window", args.window, low=0)
    horizon = _positive("--horizon", args.horizon)
    rate = number("--publish-rate", args.publish_rate, low=0, high=1e4, high_open=False)
    period = _positive("--period", args.period)
    stale_after = number("--stale-after", args.stale_after, low=0)
    silent = _positive("--exit-when-silent", args.exit_when_silent)
    duration = _positive("--duration", args.duration)
    if args.message not in STATUS_FORMATS:
        raise CliError(
            f"--message must be one of {', '.join(STATUS_FORMATS)}, got {args.message!r}"
        )
    torques = (*TORQUES, "commanded+gravity")
    if args.torque not in torques:
        raise CliError(f"--torque must be one of {', '.join(torques)}, got {args.torque!r}")
    if args.model is not None and args.friction is not None:
        raise CliError("--model and --friction: give one of them (a model holds its friction)")
    if args.model is not None and not Path(args.model).is_file():
        raise CliError(f"--model {args.model!r} is not a file")
    if "mode=w" in args.lcm_url or "mode=a" in args.lcm_url:
        raise CliError(f"--lcm-url {args.lcm_url!r}: monitor reads; a log is read without ?mode=")
    try:
        check_lcm_url(args.lcm_url, flag="--lcm-url")
    except ValueError as e:
        raise CliError(str(e)) from None
    threshold = _threshold(args.threshold)
    joints = None if args.joints is None else [j.strip() for j in args.joints.split(",")]
    if str(args.out) == "":  # Path("") is the current folder: refused as every command does
        raise CliError("--out must name a folder, got ''")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {args.out!r} exists and is not a folder")
    _monitor(
        args,
        window=window,
        horizon=horizon,
        threshold=threshold,
        joints=joints,
        period=period,
        stale_after=stale_after,
        rate=rate,
        silent=silent,
        duration=duration,
    )


def _threshold(text):
    """A number (J) or a calibration file."""
    if text is None:
        return 0.02
    if text.endswith(".json") or Path(text).is_file():
        from drake_fdi.calibration import ThresholdCalibration

        try:
            return ThresholdCalibration.load(text)
        except ValueError as e:
            raise CliError(f"--threshold: {e}") from None
    # a floor of 1e300 J masks every fault: the plausible range of a calibration file's
    return number("--threshold", text, low=0, high=1e6, high_open=False)


def _monitor(
    args, *, window, horizon, threshold, joints, period, stale_after, rate, silent, duration
):
    from drake_fdi.isolation import IsolatorConfig
    from drake_fdi.lcm_messages import open_lcm
    from drake_fdi.live import LiveMonitor, StreamConfig
    from drake_fdi.model import EnergyModel

    plant, is_arm = robot(args)
    if args.model is not None:
        model = load_model(args.model, plant, args)
    else:
        model = EnergyModel.of_plant(plant, friction_model(args.friction, plant, is_arm=is_arm))
    try:
        isolator = IsolatorConfig() if horizon is None else IsolatorConfig(horizon=horizon)
        isolator.validate()
    except ValueError as e:
        message = str(e)
        raise CliError("--" + message if message.startswith("horizon") else message) from None
    stream = StreamConfig(sample_period=period, stale_after=stale_after, publish_period=1.0 / rate)

    def report(line):
        print(line, flush=True)

    try:
        monitor = LiveMonitor(
            plant,
            model,
            threshold=threshold,
            message=args.message,
            torque=args.torque,
            joint_map=joints,
            channel=args.channel,
            publish=args.publish,
            record=args.out,
            report=report,
            stream=stream,
            window=window,
            isolator=isolator,
        )
    except ValueError as e:
        message = str(e)
        for name, flag in (
            ("joint_map", "--joints"),
            ("record", "--out"),
            ("threshold", "--threshold"),
        ):
            if message.startswith(name):
                message = flag + message[len(name) :]
        raise CliError(message) from None
    monitor.record.extra = {
        "command": command_line(NAME),
        "lcm_url": args.lcm_url,
        "urdf": args.urdf,
        "model": args.model,
        "threshold": args.threshold,
    }
    gc.collect()
    gc.freeze()  # the plant, the model and the kernel live as long as the process: a full
    # collection then skips them (measured: a gen-2 pass paused the monitor 23 ms)
    stop = []

    def on_signal(number_, _frame):
        stop.append(signal.Signals(number_).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    lcm = open_lcm(args.lcm_url, flag="--lcm-url")
    published = f"; the verdict on {args.publish} at {rate:g} Hz" if args.publish else ""
    print(
        f"listening on {args.lcm_url}, channel {monitor.channel} ({monitor.format.type_name})"
        f"{published}; recording into {args.out} (Ctrl-C to stop)",
        flush=True,
    )
    start = time.monotonic()
    reason = None
    try:
        while not stop:
            monitor.poll(lcm, 0.1)
            now = time.monotonic()
            if silent is not None and monitor.silence() >= silent:
                reason = f"no message for {silent:g} s"
                break
            if duration is not None and now - start >= duration:
                reason = f"--duration {duration:g} s"
                break
    except ValueError as e:  # the first messages do not fit: nothing monitored
        message = str(e)
        if message.startswith("sample_period"):
            message = "--period" + message[len("sample_period") :]
        raise CliError(message) from None
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(f"stopping: {reason or (stop[0] if stop else 'stopped')}", flush=True)
    monitor.close()
    written = _written(args.out)
    failure = monitor.record.failure
    if failure is None:
        print(f"wrote {args.out}: {', '.join(written)}")
    else:  # said once on stderr when it happened
        print(
            f"wrote {args.out} in part (it could not be recorded whole): "
            f"{', '.join(written) or 'nothing'}"
        )
    offline = _offline_command(args, monitor, threshold, window, horizon)
    if offline:
        print(f"offline: {offline}")
    sys.stdout.flush()


def _written(folder) -> list[str]:
    from drake_fdi.live import RECORD_FILES, _is_log

    if not Path(folder).is_dir():
        return []
    return sorted(
        p.name for p in Path(folder).iterdir() if p.name in RECORD_FILES or _is_log(p.name)
    )


def _offline_command(args, monitor, threshold, window, horizon) -> str | None:
    """The drake-fdi analyze command that gives the last run's verdict from its log."""
    from drake_fdi.calibration import ThresholdCalibration

    runs = monitor.runs
    if not runs or not runs[-1].get("log"):
        return None
    log = Path(args.out) / runs[-1]["log"]
    parts = ["drake-fdi analyze", str(log), "--out", str(Path(args.out) / "analysis")]
    for flag, value in (("--urdf", args.urdf), ("--base", args.base), ("--model", args.model)):
        if value is not None:
            parts += [flag, value]
    if args.friction is not None:
        parts += ["--friction", args.friction]
    if isinstance(threshold, ThresholdCalibration):
        parts += ["--threshold", str(args.threshold)]  # the calibration file
    else:
        parts += ["--threshold", repr(threshold)]
    if window != 1.0:
        parts += ["--window", repr(window)]
    if horizon is not None:
        parts += ["--horizon", repr(horizon)]
    return " ".join(parts + ["--skip-invalid"])
