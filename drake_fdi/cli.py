"""The ``drake-fdi`` command line.

drake-fdi simulate --fault efficiency:joint=1:magnitude=0.05 --out out/
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from drake_fdi.arm import PAPER_DURATION, PAPER_FAULT_START
from drake_fdi.faults import FAULT_KINDS, make_fault

# What ``magnitude=`` means for each kind.
_MAGNITUDE_FIELD = {
    "resistance": "magnitude",
    "efficiency": "fraction",
    "vibration": "amplitude",
    "locked": "stiffness",
}
_INT_FIELDS = {"joint"}
_STR_FIELDS = {"waveform"}

FAULT_HELP = f"""\
fault syntax:  KIND:joint=J:magnitude=K[:start=S][:end=E][:FIELD=VALUE ...]
  KIND       one of {", ".join(sorted(FAULT_KINDS))}
  joint=J    0-based actuator index (joint=0 is the paper's J1)
  magnitude  resistance: torque K (N m) of f = -K sgn(qdot)          (eq. 11)
             efficiency: lost fraction K in (0, 1] of f = -K tau       (eq. 12)
             vibration:  amplitude K (N m) of f = K s(2 pi f t)        (eq. 14)
             locked:     stiffness of the PD law holding the joint     (eq. 13)
  start=S    onset (s), default {PAPER_FAULT_START:g};  end=E  end (s), default: permanent
  extra fields: vibration frequency=HZ (required), waveform=sine|square;
                locked position=RAD, damping=D; resistance velocity_tolerance=EPS
examples:
  drake-fdi simulate --fault resistance:joint=0:magnitude=10 --out out/
  drake-fdi simulate --fault efficiency:joint=1:magnitude=0.05 \\
                     --fault vibration:joint=0:magnitude=2:frequency=5:start=12 --out out/
"""


class CliError(Exception):
    """A user error: printed as one line on stderr, exit status 2."""


def parse_fault(text: str):
    """A fault object from ``KIND:joint=J:magnitude=K[:start=S][:end=E]...``."""
    parts = text.split(":")
    kind = parts[0].strip()
    if kind not in FAULT_KINDS:
        raise CliError(
            f"--fault {text!r}: unknown kind {kind!r}; expected one of "
            f"{', '.join(sorted(FAULT_KINDS))}"
        )
    fields: dict = {"start": PAPER_FAULT_START}
    for part in parts[1:]:
        if "=" not in part:
            raise CliError(f"--fault {text!r}: {part!r} is not FIELD=VALUE")
        key, value = (s.strip() for s in part.split("=", 1))
        if key == "magnitude":
            key = _MAGNITUDE_FIELD[kind]
        known = {f.name for f in dataclasses.fields(FAULT_KINDS[kind])}
        if key not in known:
            raise CliError(
                f"--fault {text!r}: unknown field(s) [{key!r}] for kind {kind!r}; "
                f"expected magnitude or one of {sorted(known)}"
            )
        try:
            if key in _INT_FIELDS:
                fields[key] = int(value)
            elif key in _STR_FIELDS:
                fields[key] = value
            else:
                fields[key] = float(value)
        except ValueError:
            expected = "an integer" if key in _INT_FIELDS else "a number"
            raise CliError(f"--fault {text!r}: {key} must be {expected}, got {value!r}") from None
    try:
        return make_fault(kind, **fields)
    except (ValueError, TypeError) as e:
        raise CliError(f"--fault {text!r}: {e}") from None


class _Progress:
    """A one-line progress display on stderr (a bar on a terminal, steps otherwise)."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.start = time.perf_counter()
        self._last_decile = -1

    def __call__(self, t: float, total: float):
        frac = min(max(t / total, 0.0), 1.0)
        elapsed = time.perf_counter() - self.start
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(
                f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  t={t:6.2f} s  {elapsed:5.1f} s"
            )
            if frac >= 1.0:
                self.stream.write("\n")
        else:
            decile = int(10 * frac)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(
                    f"{self.label}: {100 * frac:3.0f}% (t={t:.2f} s, {elapsed:.1f} s)\n"
                )
        self.stream.flush()


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2
        raise CliError(message)


def _make_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="drake-fdi",
        description="Energy-based actuator fault detection and isolation in Drake.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sim = sub.add_parser(
        "simulate",
        help="simulate the paper's 2-link arm with injected faults",
        description="Simulates the paper's 2-link arm tracking its 20 s trajectory under "
        "PID control, with the given actuator faults, and writes DIR/log.npz (every "
        "signal) and figures.",
        epilog=FAULT_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sim.add_argument(
        "--fault", action="append", default=[], metavar="SPEC", help="a fault (repeatable)"
    )
    sim.add_argument(
        "--duration", type=float, default=PAPER_DURATION, help="simulated time (s), default 20"
    )
    sim.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    sim.add_argument(
        "--no-monitor", action="store_true", help="simulate without the energy monitor"
    )
    sim.add_argument("--window", type=float, default=1.0, help="residual window T (s), default 1")
    sim.add_argument(
        "--model-mass-error", type=float, default=0.0, metavar="E",
        help="the monitor's inertias are the plant's x (1 + E); the threshold covers it",
    )  # fmt: skip
    sim.add_argument(
        "--model-friction-error", type=float, default=0.0, metavar="E",
        help="the monitor's friction is the plant's x (1 + E); the threshold covers it",
    )  # fmt: skip
    sim.add_argument("--quiet", action="store_true", help="no progress display")
    paper = sub.add_parser(
        "paper",
        help="reproduce the paper's Figs. 1-3 and Table I",
        description="Runs the paper's experiments on the 2-link arm (four single faults and "
        "the four cross-joint pairs of Table I, faults at 10 s, 20 s runs) and writes "
        "DIR/fig1_joints.png, DIR/fig2_resistance_j1.png, DIR/fig3_efficiency_j2.png, "
        "DIR/table1.md and DIR/results.json.",
    )
    paper.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    paper.add_argument(
        "--processes", type=int, default=2, help="worker processes (default 2, one per core)"
    )
    paper.add_argument("--quiet", action="store_true", help="no progress display")
    return parser


def _cmd_paper(args) -> None:
    from drake_fdi.paper import reproduce

    if args.processes < 1:
        raise CliError(f"--processes must be >= 1, got {args.processes}")

    def say(message):
        print(f"paper: {message}", file=sys.stderr, flush=True)

    summary = reproduce(args.out, processes=args.processes, progress=None if args.quiet else say)
    worst = max(
        err for entry in summary["single"] + summary["pairs"]
        for err in entry["identification_error"].values()
    )  # fmt: skip
    ok = all(e["status"] == "isolated" and sorted(e["isolated"]) == sorted(
        f["label"] for f in e["faults"]) for e in summary["single"] + summary["pairs"])  # fmt: skip
    print(
        f"paper: {'all 8 experiments isolated correctly' if ok else 'SOME ISOLATIONS WRONG'}, "
        f"worst identification error {100 * worst:.2f} %, {summary['run_time_s']:.0f} s; "
        f"see {args.out / 'table1.md'}"
    )


def _cmd_simulate(args) -> None:
    from drake_fdi.plotting import plot_joints
    from drake_fdi.scenario import MonitorConfig, simulate_arm

    faults = [parse_fault(s) for s in args.fault]
    if not args.duration > 0 or args.duration != args.duration:
        raise CliError(f"--duration must be > 0, got {args.duration}")
    for name in ("window", "model_mass_error", "model_friction_error"):
        if not math.isfinite(getattr(args, name)):
            raise CliError(f"--{name.replace('_', '-')} must be finite")
    if args.window <= 0:
        raise CliError(f"--window must be > 0, got {args.window}")
    config = MonitorConfig(
        window=args.window,
        model_mass_error=args.model_mass_error,
        model_friction_error=args.model_friction_error,
    )
    config.bounds()  # validates the model errors (ValueError naming them)
    args.out.mkdir(parents=True, exist_ok=True)
    progress = None if args.quiet else _Progress("simulate")
    result = simulate_arm(
        faults, duration=args.duration, monitor=not args.no_monitor, progress=progress,
        monitor_config=config,
    )  # fmt: skip
    result.save(args.out / "log.npz")
    labels = ", ".join(f.label for f in faults) or "no fault"
    plot_joints(result, args.out / "joints.png", title=f"Joint motion ({labels})")
    written = ["log.npz", "joints.png"]
    if "residual" in result:
        from drake_fdi.plotting import plot_residual

        plot_residual(result, args.out / "residual.png", title=f"Energy residual ({labels})")
        written.append("residual.png")
    patterns = None
    if "correlation" in result:
        from drake_fdi.isolation import FaultPatterns
        from drake_fdi.plotting import plot_isolation
        from drake_fdi.scenario import build_arm_diagram

        arm = build_arm_diagram(monitor=False)  # the isolator's pattern set, for the logs
        patterns = FaultPatterns(arm.plant)
        plot_isolation(result, patterns, args.out / "isolation.png",
                       title=f"Fault isolation ({labels})")  # fmt: skip
        written.append("isolation.png")
    print(
        f"simulated {args.duration:g} s in {result.metadata['wall_time']:.2f} s; "
        f"wrote {', '.join(str(args.out / w) for w in written)}"
    )
    if "detection_time" in result:
        print(_diagnosis(result, patterns.labels if patterns else None))


def _diagnosis(result, labels) -> str:
    """One line: when the fault was detected and what the isolator (``labels``) concluded."""
    from drake_fdi.isolation import STATUS_NAMES

    t_d = result["detection_time"][-1, 0]
    if math.isnan(t_d):
        return "no fault detected"
    text = f"fault detected at {t_d:.4f} s"
    if labels is not None and "status" in result:
        found = [f"{lab} (K = {k:.4g})" for lab, k, i in zip(
            labels, result["magnitude"][-1], result["isolated"][-1], strict=True) if i]  # fmt: skip
        status = STATUS_NAMES[int(result["status"][-1, 0])]
        text += f"; isolation: {status}" + (f", {', '.join(found)}" if found else "")
    return text


def main(argv=None) -> int:
    """Entry point of ``drake-fdi``; returns the exit status."""
    try:
        args = _make_parser().parse_args(argv)
        if args.command == "simulate":
            _cmd_simulate(args)
        elif args.command == "paper":
            _cmd_paper(args)
        return 0
    except (CliError, ValueError) as e:
        message = " ".join(str(e).split())  # one line
        print(f"drake-fdi: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
