"""``drake-fdi simulate``: one run of the paper's arm, or of a Scenario in YAML."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from drake_fdi.arm import ARM_JOINT_NAMES, PAPER_DURATION, PAPER_FAULT_START
from drake_fdi.cli._common import (
    CliError,
    Progress,
    command_line,
    number,
    output_folder,
    use_file_backend,
)
from drake_fdi.faults import FAULT_KINDS, FAULT_TYPES, SIZE_FIELDS, make_fault

__all__ = ["FAULT_HELP", "add_parser", "parse_fault", "run"]

NAME = "simulate"

_INT_FIELDS = {"actuator"}
_STR_FIELDS = {"waveform"}

FAULT_HELP = f"""\
fault syntax:  KIND:joint=J[:SIZE=K][:start=S][:end=E][:FIELD=VALUE ...]
  KIND       one of {", ".join(sorted(FAULT_KINDS))}
  joint=J    the arm's joint, 0-based: 0 is the paper's J1, 1 is J2 (each joint has its
             own actuator, so actuator=J means the same; give one of them)
  size       resistance: magnitude=K, torque (N m) of f = -K sgn(qdot)    (eq. 11, f1)
             efficiency: fraction=K in (0, 1] of f = -K u                 (eq. 12, f2)
             vibration:  amplitude=K (N m) of f = K s(2 pi f t)           (eq. 14, f4)
             (magnitude=K is accepted for each of them); locked (eq. 13, f3) has no
             size: stiffness=KP and damping=KD of the PD law that holds the joint
  start=S    onset (s), default {PAPER_FAULT_START:g}, before the run's end;  end=E  end (s),
             default: permanent
  extra fields: vibration frequency=HZ (required), waveform=sine|square;
                locked position=RAD; resistance velocity_tolerance=EPS
  Each field at most once.
examples:
  drake-fdi simulate --fault resistance:joint=0:magnitude=10 --out out/
  drake-fdi simulate --fault efficiency:joint=1:fraction=0.05 \\
                     --fault vibration:joint=0:amplitude=2:frequency=5:start=12 --out out/
"""

#: The run's flags and their defaults (a --scenario holds all of them).
_RUN_FLAGS = {
    "fault": [],
    "duration": str(PAPER_DURATION),
    "window": "1",
    "horizon": None,
    "model_mass_error": "0",
    "model_friction_error": "0",
    "no_monitor": False,
    "observer": False,
}


def parse_fault(text: str, *, duration: float | None = None):
    """A fault object from ``KIND:joint=J:magnitude=K[:start=S][:end=E]...``.

    Args:
        text: the ``--fault`` value (:data:`FAULT_HELP`): a kind of
            :data:`~drake_fdi.faults.FAULT_KINDS`, then ``FIELD=VALUE`` parts, each at
            most once: ``joint=`` (or ``actuator=``) an arm joint, 0-based;
            ``magnitude=`` the kind's size field (a locked joint has none);
            ``start=`` (s) defaults to
            :data:`~drake_fdi.arm.PAPER_FAULT_START`. CliError naming it otherwise.
        duration: the run's length (s); the onset must come before it. None: not
            checked.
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
        if key == "magnitude" and kind not in SIZE_FIELDS:
            raise CliError(
                f"{prefix}: a {kind} fault has no size (magnitude=); give stiffness= and "
                "damping= of the PD law that holds the joint"
            )
        if key == "magnitude":
            key = SIZE_FIELDS[kind]
        elif key == "joint":
            key = "actuator"
        if key not in known:
            others = sorted(known - {"actuator"})
            raise CliError(
                f"{prefix}: unknown field {typed!r} for kind {kind!r}; expected "
                f"joint or one of {others}"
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


def add_parser(sub) -> None:
    """Adds the ``simulate`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    types = ", ".join(f"f{j} {name}" for j, name in FAULT_TYPES.items())
    sim = sub.add_parser(
        NAME,
        help="simulate the paper's 2-link arm (or a Scenario) with injected faults",
        description="Simulates the paper's 2-link arm tracking its 20 s trajectory under "
        "PID control, with the given actuator faults (or the run a --scenario YAML "
        "describes, on any robot), and writes DIR/log.npz (every signal) and figures. "
        "Fault types in labels such as J1-f2: " + types + ".",
        epilog=FAULT_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sim.add_argument(
        "--fault", action="append", default=[], metavar="SPEC", help="a fault (repeatable)"
    )
    sim.add_argument(
        "--duration",
        default=_RUN_FLAGS["duration"],
        metavar="D",
        help=f"simulated time (s), default {PAPER_DURATION:g}",
    )
    sim.add_argument("--out", required=True, metavar="DIR", help="output folder")
    sim.add_argument(
        "--no-monitor", action="store_true", help="simulate without the energy monitor"
    )
    sim.add_argument(
        "--window",
        default=_RUN_FLAGS["window"],
        metavar="T",
        help="residual window T (s), default 1",
    )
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


def _options(args) -> dict:
    """The simulate command's options, checked (before Drake is imported)."""
    duration = number("--duration", args.duration, low=0)
    faults = [parse_fault(s, duration=duration) for s in args.fault]
    window = number("--window", args.window, low=0)
    isolator = {}
    if args.horizon is not None:
        isolator["horizon"] = number("--horizon", args.horizon, low=0)
    return dict(
        faults=faults,
        duration=duration,
        window=window,
        isolator=isolator,
        model_mass_error=number("--model-mass-error", args.model_mass_error, low=-1, high=1),
        model_friction_error=number(
            "--model-friction-error", args.model_friction_error, low=-1, high=1
        ),
    )


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or input file.

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    if args.observer and args.no_monitor:
        raise CliError("--observer runs beside the monitor: drop --no-monitor")
    if args.scenario is not None:
        given = [
            f"--{k.replace('_', '-')}"
            for k, default in _RUN_FLAGS.items()
            if getattr(args, k) != default
        ]
        if given:
            raise CliError(f"--scenario holds the whole run: drop {', '.join(given)}")
        if not Path(args.scenario).is_file():
            raise CliError(f"--scenario {args.scenario!r} is not a file")
        options = {"scenario": args.scenario}
    else:
        options = _options(args)
    inputs = [args.scenario] if args.scenario else []
    folder = output_folder(args.out, inputs=inputs)
    with folder:  # a failed run (a full disk among them) leaves --out as it was
        _simulate(args, options, folder)


def _simulate(args, options, folder) -> None:
    use_file_backend()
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
    progress = None if args.quiet else Progress("simulate")
    try:
        if "scenario" in options:
            from drake_fdi.scenario import simulate_scenario

            result = simulate_scenario(options["scenario"], progress=progress)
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
            write_replay(result, folder.file("replay.html"), quiet=args.quiet)
        except RuntimeError as e:
            raise CliError(str(e)) from None
    if "observer_residual" in result:
        plot_observer(
            result,
            folder.file("observer.png"),
            title=f"Energy residual and momentum observer ({labels})",
        )
    written = folder.commit(command=command_line(NAME))
    print(
        f"simulated {options['duration']:g} s in {result.metadata['wall_time']:.2f} s; "
        f"wrote {', '.join(str(folder.path / w) for w in written)}, "
        f"{folder.path / 'manifest.json'}"
        + (f"; not written: {', '.join(skipped)}" if skipped else "")
    )
    if result.diagnosis is not None:
        print(result.diagnosis.summary())
    if result.observer_diagnosis is not None:
        print("momentum observer: " + result.observer_diagnosis.summary())
        if result.diagnosis is not None:
            print("combined: " + result.combined_diagnosis.summary())
