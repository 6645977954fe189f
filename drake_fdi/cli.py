"""The ``drake-fdi`` command line.

    drake-fdi simulate --fault efficiency:joint=1:magnitude=0.05 --out out/
    drake-fdi paper --out paper/
    drake-fdi identify nominal/log.npz --out model/
    drake-fdi analyze faulty/log.npz --model model/model.json --out analysis/

Arguments are parsed and checked before Drake is imported (~1–2 s), so a typo is
reported at once: one line on stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from drake_fdi._cli_logs import add_commands, run_analyze, run_identify
from drake_fdi.arm import ARM_JOINT_NAMES
from drake_fdi.faults import FAULT_KINDS, FAULT_TYPES, make_fault
from drake_fdi.paper import PAPER_DURATION, PAPER_FAULT_START

__all__ = ["main", "parse_fault"]

# What ``magnitude=`` means for each kind.
_MAGNITUDE_FIELD = {
    "resistance": "magnitude",
    "efficiency": "fraction",
    "vibration": "amplitude",
    "locked": "stiffness",
}
_INT_FIELDS = {"actuator"}
_STR_FIELDS = {"waveform"}

FAULT_HELP = f"""\
fault syntax:  KIND:joint=J:magnitude=K[:start=S][:end=E][:FIELD=VALUE ...]
  KIND       one of {", ".join(sorted(FAULT_KINDS))}
  joint=J    the arm's joint, 0-based: 0 is the paper's J1, 1 is J2 (each joint has its
             own actuator, so actuator=J means the same; give one of them)
  magnitude  resistance: torque K (N m) of f = -K sgn(qdot)          (eq. 11, f1)
             efficiency: lost fraction K in (0, 1] of f = -K u         (eq. 12, f2)
             locked:     stiffness of the PD law holding the joint     (eq. 13, f3)
             vibration:  amplitude K (N m) of f = K s(2 pi f t)        (eq. 14, f4)
  start=S    onset (s), default {PAPER_FAULT_START:g}, before the run's end;  end=E  end (s),
             default: permanent
  extra fields: vibration frequency=HZ (required), waveform=sine|square;
                locked position=RAD, damping=D; resistance velocity_tolerance=EPS
  Each field at most once.
examples:
  drake-fdi simulate --fault resistance:joint=0:magnitude=10 --out out/
  drake-fdi simulate --fault efficiency:joint=1:magnitude=0.05 \\
                     --fault vibration:joint=0:magnitude=2:frequency=5:start=12 --out out/
"""


class CliError(Exception):
    """A user error: printed as one line on stderr, exit status 2."""


def parse_fault(text: str, *, duration: float | None = None):
    """A fault object from ``KIND:joint=J:magnitude=K[:start=S][:end=E]...``.

    ``duration``: the run's length; the onset must come before it.
    """
    prefix = f"--fault {text!r}"
    parts = text.split(":")
    kind = parts[0].strip()
    if kind not in FAULT_KINDS:
        raise CliError(
            f"{prefix}: unknown kind {kind!r}; expected one of {', '.join(sorted(FAULT_KINDS))}"
        )
    known = {f.name for f in dataclasses.fields(FAULT_KINDS[kind])}
    fields: dict = {}
    given: dict = {}
    for part in parts[1:]:
        if "=" not in part:
            raise CliError(f"{prefix}: {part!r} is not FIELD=VALUE")
        key, value = (s.strip() for s in part.split("=", 1))
        typed = key
        if key == "magnitude":
            key = _MAGNITUDE_FIELD[kind]
        elif key == "joint":
            key = "actuator"
        if key not in known:
            others = sorted(known - {"actuator"})
            raise CliError(
                f"{prefix}: unknown field {typed!r} for kind {kind!r}; expected "
                f"joint, magnitude or one of {others}"
            )
        if key in given:
            raise CliError(
                f"{prefix}: {typed}= given twice ({given[key]}= and {typed}=); give each field once"
            )
        given[key] = typed
        try:
            if key in _INT_FIELDS:
                fields[key] = int(value)
            elif key in _STR_FIELDS:
                fields[key] = value
            else:
                fields[key] = float(value)
        except ValueError:
            expected = "an integer" if key in _INT_FIELDS else "a number"
            raise CliError(f"{prefix}: {typed} must be {expected}, got {value!r}") from None
    fields.setdefault("start", PAPER_FAULT_START)
    actuator = fields.get("actuator")
    if actuator is not None and not 0 <= actuator < len(ARM_JOINT_NAMES):
        joints = ", ".join(f"{i} ({n})" for i, n in enumerate(ARM_JOINT_NAMES))
        raise CliError(f"{prefix}: joint must be one of the arm's joints {joints}, got {actuator}")
    try:
        fault = make_fault(kind, **fields)
    except (ValueError, TypeError) as e:
        raise CliError(f"{prefix}: {e}") from None
    if duration is not None and fault.start >= duration:
        raise CliError(
            f"{prefix}: start={fault.start:g} s is not before the end of the run "
            f"(--duration {duration:g} s)"
        )
    return fault


def _number(
    flag: str, text: str, *, low=None, high=None, low_open=True, high_open=True, integer=False
):
    """The value of ``flag`` (as the user typed it: ``text``), range-checked."""
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise CliError(f"{flag} must be {kind}, got {text!r}") from None
    if not math.isfinite(value):
        raise CliError(f"{flag} must be finite, got {text!r}")
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        interval = (
            ("(" if low_open or low is None else "[")
            + f"{lo}, {hi}"
            + (")" if high_open or high is None else "]")
        )
        raise CliError(f"{flag} must be in {interval}, got {text!r}")
    return value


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
    types = ", ".join(f"f{j} {name}" for j, name in FAULT_TYPES.items())
    sim = sub.add_parser(
        "simulate",
        help="simulate the paper's 2-link arm with injected faults",
        description="Simulates the paper's 2-link arm tracking its 20 s trajectory under "
        "PID control, with the given actuator faults, and writes DIR/log.npz (every "
        "signal) and figures. Fault types in labels such as J1-f2: " + types + ".",
        epilog=FAULT_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sim.add_argument(
        "--fault", action="append", default=[], metavar="SPEC", help="a fault (repeatable)"
    )
    sim.add_argument(
        "--duration",
        default=str(PAPER_DURATION),
        metavar="D",
        help=f"simulated time (s), default {PAPER_DURATION:g}",
    )
    sim.add_argument("--out", required=True, metavar="DIR", help="output folder")
    sim.add_argument(
        "--no-monitor", action="store_true", help="simulate without the energy monitor"
    )
    sim.add_argument("--window", default="1", metavar="T", help="residual window T (s), default 1")
    sim.add_argument(
        "--horizon",
        default=None,
        metavar="T_F",
        help="isolation horizon after the detection (s), default 2",
    )
    sim.add_argument(
        "--model-mass-error",
        default="0",
        metavar="E",
        help="the monitor's inertias are the plant's x (1 + E), -1 < E < 1; the threshold "
        "covers it",
    )
    sim.add_argument(
        "--model-friction-error",
        default="0",
        metavar="E",
        help="the monitor's friction is the plant's x (1 + E), -1 < E < 1; the threshold covers it",
    )
    sim.add_argument(
        "--observer",
        action="store_true",
        help="run the momentum observer beside the energy residual (observer.png)",
    )
    sim.add_argument(
        "--replay",
        action="store_true",
        help="write replay.html: a Meshcat replay of the run (opens in a browser)",
    )
    sim.add_argument(
        "--scenario",
        default=None,
        metavar="FILE.yaml",
        help="the whole run as a drake_fdi.Scenario in YAML (instead of the "
        "run's flags: --fault, --duration, --window, --horizon, model errors)",
    )
    sim.add_argument("--quiet", action="store_true", help="no progress display")
    paper = sub.add_parser(
        "paper",
        help="reproduce the paper's Figs. 1-3 and Table I",
        description="Runs the paper's experiments on the 2-link arm (four single faults and "
        "the four cross-joint pairs of Table I, faults at 10 s, 20 s runs) and writes "
        "DIR/fig1_joints.png, DIR/fig2_resistance_j1.png, DIR/fig3_efficiency_j2.png, "
        "DIR/table1.md and DIR/results.json.",
    )
    paper.add_argument("--out", required=True, metavar="DIR", help="output folder")
    paper.add_argument(
        "--processes", default="2", metavar="N", help="worker processes (default 2, one per core)"
    )
    paper.add_argument("--quiet", action="store_true", help="no progress display")
    add_commands(sub)
    camp = sub.add_parser(
        "campaign",
        help="Monte Carlo campaign of randomized runs with FDI metrics",
        description="Runs CONFIG's randomized runs of the arm (on Dask: a local cluster, or "
        "--scheduler), writes DIR/runs/run-NNNNN.json one by one (a rerun skips what is "
        "done), then DIR/metrics.json, DIR/metrics.md, DIR/roc.png, DIR/delays.png and "
        "DIR/confusion.png. `--print-config` writes a commented example CONFIG.",
    )
    camp.add_argument("config", nargs="?", metavar="CONFIG.yaml", help="the campaign")
    camp.add_argument("--out", metavar="DIR", help="output folder")
    camp.add_argument("--workers", default="2", metavar="N", help="local workers, default 2")
    camp.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a running Dask scheduler (e.g. tcp://host:8786)",
    )
    camp.add_argument("--runs", default=None, metavar="N", help="override the number of runs")
    camp.add_argument(
        "--print-config", action="store_true", help="print a commented example CONFIG and exit"
    )
    camp.add_argument("--quiet", action="store_true", help="no progress display")
    return parser


def _use_file_backend():
    """Only the command line chooses matplotlib's backend (files, no screen)."""
    import matplotlib

    matplotlib.use("Agg")


def _cmd_paper(args) -> None:
    processes = _number("--processes", args.processes, low=1, low_open=False, integer=True)
    _output_folder(args.out).discard()  # checked before the runs
    _use_file_backend()
    from drake_fdi.paper import reproduce
    from drake_fdi.results import SimulationError

    def say(message):
        print(f"paper: {message}", file=sys.stderr, flush=True)

    try:
        summary = reproduce(args.out, processes=processes, progress=None if args.quiet else say)
    except SimulationError as e:
        raise CliError(str(e)) from None
    worst = max(
        err
        for entry in summary["single"] + summary["pairs"]
        for err in entry["identification_error"].values()
    )
    ok = all(
        e["status"] == "isolated"
        and sorted(e["isolated"]) == sorted(f["label"] for f in e["faults"])
        for e in summary["single"] + summary["pairs"]
    )
    print(
        f"paper: {'all 8 experiments isolated correctly' if ok else 'SOME ISOLATIONS WRONG'}, "
        f"worst identification error {100 * worst:.2f} %, {summary['run_time_s']:.0f} s; "
        f"see {Path(args.out) / 'table1.md'}"
    )


def _cmd_campaign(args) -> None:
    workers = _number("--workers", args.workers, low=1, low_open=False, integer=True)
    runs = (
        None
        if args.runs is None
        else _number("--runs", args.runs, low=1, low_open=False, integer=True)
    )
    if args.print_config:
        from drake_fdi.campaign import EXAMPLE_CONFIG

        text = EXAMPLE_CONFIG
        if runs is not None:
            text = (
                "\n".join(
                    f"runs: {runs}" if line.startswith("runs:") else line
                    for line in text.splitlines()
                )
                + "\n"
            )
        sys.stdout.write(text)
        return
    if args.config is None or args.out is None:
        raise CliError("campaign needs CONFIG.yaml and --out DIR (or --print-config)")
    if not Path(args.config).is_file():
        raise CliError(f"CONFIG {args.config!r} is not a file")
    _output_folder(args.out).discard()  # checked before the runs
    _use_file_backend()
    from dataclasses import replace

    from drake_fdi.campaign import load_campaign, run_campaign

    try:
        config = load_campaign(args.config)
        if runs is not None:
            base = config.base
            config = replace(config, runs=runs)
            config.base = base
        m = run_campaign(
            config, args.out, workers=workers, scheduler=args.scheduler, progress=not args.quiet
        )
    except ValueError as e:
        raise CliError(str(e)) from None

    def pct(x):
        return "—" if x is None else f"{100 * x:.1f} %"

    print(
        f"campaign: {m['runs']} runs ({m['failed']} failed); false alarms "
        f"{pct(m['false_alarm_rate'])} of nominal runs; detected within {m['deadline']:g} s "
        f"{pct(m['detection_rate'])}; isolated right {pct(m['isolation_accuracy'])}; see "
        f"{Path(args.out) / 'metrics.md'}"
    )


def _simulate_options(args) -> dict:
    """The simulate command's options, checked (before Drake is imported)."""
    duration = _number("--duration", args.duration, low=0)
    faults = [parse_fault(s, duration=duration) for s in args.fault]
    window = _number("--window", args.window, low=0)
    isolator = {}
    if args.horizon is not None:
        isolator["horizon"] = _number("--horizon", args.horizon, low=0)
    return dict(
        faults=faults,
        duration=duration,
        window=window,
        isolator=isolator,
        model_mass_error=_number("--model-mass-error", args.model_mass_error, low=-1, high=1),
        model_friction_error=_number(
            "--model-friction-error", args.model_friction_error, low=-1, high=1
        ),
    )


def _output_folder(path):
    """The run's OutputFolder, checked before anything runs (one-line errors)."""
    from drake_fdi._outputs import OutputFolder

    try:
        return OutputFolder(path, flag="--out")
    except ValueError as e:
        raise CliError(str(e)) from None


def _cmd_simulate(args) -> None:
    if args.observer and args.no_monitor:
        raise CliError("--observer runs beside the monitor: drop --no-monitor")
    if args.scenario is not None:
        defaults = _make_parser().parse_args(["simulate", "--out", "x"])
        given = [
            f"--{k.replace('_', '-')}"
            for k in (
                "fault",
                "duration",
                "window",
                "horizon",
                "model_mass_error",
                "model_friction_error",
                "no_monitor",
                "observer",
            )
            if getattr(args, k) != getattr(defaults, k)
        ]
        if given:
            raise CliError(f"--scenario holds the whole run: drop {', '.join(given)}")
        if not Path(args.scenario).is_file():
            raise CliError(f"--scenario {args.scenario!r} is not a file")
        options = {"scenario": args.scenario}
    else:
        options = _simulate_options(args)
    folder = _output_folder(args.out)
    try:
        _simulate(args, options, folder)
    finally:
        folder.discard()  # no-op after a commit


def _simulate(args, options, folder) -> None:
    _use_file_backend()
    from drake_fdi.experiment import simulate_arm
    from drake_fdi.isolation import IsolatorConfig
    from drake_fdi.monitor import MonitorConfig
    from drake_fdi.plotting import plot_isolation, plot_joints, plot_observer, plot_residual
    from drake_fdi.results import SimulationError

    if "scenario" in options:
        from drake_fdi.scenario import load_scenario

        try:
            scenario = load_scenario(options["scenario"])
        except ValueError as e:
            raise CliError(f"--scenario {options['scenario']!r}: {e}") from None
        options = {"duration": scenario.duration, "scenario": scenario}
    config = None
    if "scenario" not in options:
        try:
            config = MonitorConfig(
                window=options["window"],
                observe=args.observer,
                isolator=IsolatorConfig(**options["isolator"]),
            )
            config.validate()
        except ValueError as e:  # name the flag, not the field
            field, _, rest = str(e).partition(" ")
            raise CliError(f"--{field.replace('_', '-')} {rest}") from None
    progress = None if args.quiet else _Progress("simulate")
    try:
        if "scenario" in options:
            result = simulate_arm(scenario=options["scenario"], progress=progress)
        else:
            result = simulate_arm(
                options["faults"],
                duration=options["duration"],
                monitor=not args.no_monitor,
                progress=progress,
                monitor_config=config,
                model_mass_error=options["model_mass_error"],
                model_friction_error=options["model_friction_error"],
            )
    except SimulationError as e:
        raise CliError(str(e)) from None
    result.save(folder.file("log.npz"))
    labels = ", ".join(f["label"] for f in result.metadata["faults"]) or "no fault"
    plot_joints(result, folder.file("joints.png"), title=f"Joint motion ({labels})")
    skipped = []
    if "residual" in result:
        plot_residual(result, folder.file("residual.png"), title=f"Energy residual ({labels})")
    if (
        "correlation" in result
        and plot_isolation(
            result, folder.file("isolation.png"), title=f"Fault isolation ({labels})"
        )
        is None
    ):
        skipped.append("isolation.png (no fault detected)")
    if args.replay:
        from drake_fdi.replay import write_replay

        try:
            write_replay(result, folder.file("replay.html"))
        except RuntimeError as e:
            raise CliError(str(e)) from None
    if "observer_residual" in result:
        plot_observer(
            result,
            folder.file("observer.png"),
            title=f"Energy residual and momentum observer ({labels})",
        )
    written = folder.commit(command="drake-fdi simulate " + " ".join(sys.argv[2:]))
    print(
        f"simulated {options['duration']:g} s in {result.metadata['wall_time']:.2f} s; "
        f"wrote {', '.join(str(folder.path / w) for w in written)}, "
        f"{folder.path / 'manifest.json'}"
        + (f"; not written: {', '.join(skipped)}" if skipped else "")
    )
    if result.diagnosis is not None:
        print(result.diagnosis.summary())
    if "observer_diagnosis" in result.metadata:
        from drake_fdi.diagnosis import Diagnosis

        print(
            "momentum observer: "
            + Diagnosis.from_dict(result.metadata["observer_diagnosis"]).summary()
        )


def main(argv=None) -> int:
    """Entry point of ``drake-fdi``; returns the exit status."""
    try:
        args = _make_parser().parse_args(argv)
        if args.command == "simulate":
            _cmd_simulate(args)
        elif args.command == "paper":
            _cmd_paper(args)
        elif args.command == "campaign":
            _cmd_campaign(args)
        elif args.command in ("identify", "analyze"):
            run = run_identify if args.command == "identify" else run_analyze
            _use_file_backend()
            run(args, number=_number, output_folder=_output_folder, error=CliError)
        return 0
    except (CliError, ValueError) as e:
        message = " ".join(str(e).split())  # one line
        print(f"drake-fdi: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
