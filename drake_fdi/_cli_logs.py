"""``drake-fdi identify`` and ``drake-fdi analyze``: the offline pipeline on log files.

Arguments are checked before Drake is imported; errors are one line (see cli.py).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_commands", "run_analyze", "run_identify"]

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


def _common(parser) -> None:
    parser.add_argument("log", metavar="LOG", help="the log (.npz or .csv)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--urdf", metavar="FILE", help="the robot (default: the paper's arm)")
    parser.add_argument("--base", metavar="LINK", help="the link welded to the world")
    parser.add_argument(
        "--window", default="1", metavar="T", help="residual window T (s), default 1"
    )


def add_commands(sub) -> None:
    """Adds the ``identify`` and ``analyze`` subcommands to ``sub``."""
    ident = sub.add_parser(
        "identify",
        help="identify the monitor's model from a nominal log",
        description="Fits the inertial parameters of every moving body and a Coulomb + "
        "viscous correction of the prior friction to a nominal (fault-free) log, by least "
        "squares on the windowed energy balance, ridge toward the prior chosen by blocked "
        "cross-validation, physically consistent. Writes DIR/model.json, "
        "DIR/identification.json (the report) and DIR/identification.png (the residual "
        "before and after).",
        epilog=LOG_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(ident)
    ident.add_argument(
        "--friction",
        default=None,
        metavar="PRIOR",
        help="prior friction: paper (default for the arm), none, or FILE.json",
    )
    ident.add_argument(
        "--block", default="2", metavar="B", help="cross-validation block length (s), default 2"
    )
    ident.add_argument(
        "--prior-mass-error",
        default="0",
        metavar="E",
        help="the prior's inertias are the URDF's x (1 + E), -1 < E < 1",
    )
    ident.add_argument(
        "--prior-friction-error",
        default="0",
        metavar="E",
        help="the prior friction is PRIOR x (1 + E), -1 < E < 1",
    )
    analyze = sub.add_parser(
        "analyze",
        help="run the monitor on a log: detection, isolation, magnitudes",
        description="Runs residual -> threshold -> detection -> isolation -> "
        "identification on a log with the blocks' kernels. Writes DIR/analysis.npz (every "
        "signal, as drake_fdi.SimulationResult), DIR/residual.png and, once a fault was "
        "detected, DIR/isolation.png; prints the diagnosis.",
        epilog=LOG_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(analyze)
    analyze.add_argument("--model", metavar="FILE", help="an identified model (model.json)")
    analyze.add_argument(
        "--friction",
        default=None,
        metavar="PRIOR",
        help="without --model: the friction model (as for identify)",
    )
    analyze.add_argument(
        "--threshold", default=None, metavar="TH", help="constant threshold (J), default 0.02"
    )
    analyze.add_argument(
        "--calibrate",
        default=None,
        metavar="NOMINAL",
        help="calibrate the threshold on this nominal log instead",
    )
    analyze.add_argument(
        "--margin",
        default="1.5",
        metavar="M",
        help="with --calibrate: th = M x max |r_E| on it, default 1.5",
    )
    analyze.add_argument(
        "--horizon", default=None, metavar="T_F", help="isolation horizon (s), default 2"
    )
    analyze.add_argument(
        "--skip-invalid",
        action="store_true",
        help="skip NaN/inf stretches (reported) instead of refusing the log",
    )


def _robot(args, error):
    from drake_fdi.logs import plant_from_urdf

    if args.urdf is None:
        from drake_fdi.arm import two_link_arm_urdf

        return plant_from_urdf(two_link_arm_urdf()), True
    try:
        return plant_from_urdf(args.urdf, base=args.base), False
    except ValueError as e:
        raise error(f"--urdf: {e}") from None


def _friction(text, plant, *, is_arm: bool, error):
    from drake_fdi.arm import PAPER_FRICTION
    from drake_fdi.friction import CoulombViscousFriction, friction_from_dict

    if text is None:
        text = "paper" if is_arm else None
    if text is None:
        raise error("--friction: give the prior friction of this robot (paper, none or FILE.json)")
    if text == "paper":
        return PAPER_FRICTION.for_plant(plant)
    if text == "none":
        return CoulombViscousFriction(0.0, 0.0).for_plant(plant)
    try:
        data = json.loads(Path(text).read_text())
        return friction_from_dict(data.get("friction", data)).for_plant(plant)
    except (OSError, ValueError) as e:
        raise error(f"--friction {text!r}: {e}") from None


def run_identify(args, *, number, output_folder, error) -> None:
    window = number("--window", args.window, low=0)
    block = number("--block", args.block, low=0)
    mass_error = number("--prior-mass-error", args.prior_mass_error, low=-1, high=1)
    friction_error = number("--prior-friction-error", args.prior_friction_error, low=-1, high=1)
    if not Path(args.log).is_file():
        raise error(f"LOG {args.log!r} is not a file")
    folder = output_folder(args.out)
    try:
        _identify(
            args,
            folder,
            window=window,
            block=block,
            mass_error=mass_error,
            friction_error=friction_error,
            error=error,
        )
    finally:
        folder.discard()


def _identify(args, folder, *, window, block, mass_error, friction_error, error) -> None:
    from drake_fdi.energy import EnergyBalance
    from drake_fdi.identification import identify_energy_model
    from drake_fdi.logs import load_log
    from drake_fdi.model import EnergyModel, scaled_inertia_context
    from drake_fdi.plotting import plot_identification

    plant, is_arm = _robot(args, error)
    friction = _friction(args.friction, plant, is_arm=is_arm, error=error)
    friction = friction.scaled(1.0 + friction_error)
    prior = scaled_inertia_context(plant, 1.0 + mass_error)
    try:
        t, x, u, info = load_log(args.log, plant)
        model = identify_energy_model(
            plant, t, x, u, friction=friction, prior=prior, window=window, block=block
        )
    except ValueError as e:
        raise error(str(e)) from None
    model.save(folder.file("model.json"))
    folder.file("identification.json").write_text(
        json.dumps(model.report, indent=2, default=float) + "\n"
    )
    residuals = {
        "prior": EnergyBalance(plant, EnergyModel.of_plant(plant, friction, prior)).residual(
            t, x, u, window=window
        ),
        "identified": EnergyBalance(plant, model).residual(t, x, u, window=window),
    }
    plot_identification(t, residuals, block=block, path=folder.file("identification.png"))
    written = folder.commit(command="drake-fdi identify " + " ".join(sys.argv[2:]))
    print(f"wrote {', '.join(str(folder.path / w) for w in written)}")
    for k, fold in enumerate(model.report["folds"]):
        print(
            f"fold {k}: held-out residual std {fold['heldout_std']:.3g} J, max "
            f"{fold['heldout_max']:.3g} J (prior model: std {fold['prior_heldout_std']:.3g} J, "
            f"max {fold['prior_heldout_max']:.3g} J)"
        )
    if info["at_rest"]:
        print(f"joints not in the log, taken at rest: {', '.join(info['at_rest'])}")


def run_analyze(args, *, number, output_folder, error) -> None:
    window = number("--window", args.window, low=0)
    margin = number("--margin", args.margin, low=1, low_open=False)
    threshold = None if args.threshold is None else number("--threshold", args.threshold, low=0)
    horizon = None if args.horizon is None else number("--horizon", args.horizon, low=0)
    if threshold is not None and args.calibrate is not None:
        raise error("--threshold and --calibrate: give one of them")
    if args.model is not None and args.friction is not None:
        raise error("--model and --friction: give one of them (a model holds its friction)")
    for flag, value in (
        ("LOG", args.log),
        ("--model", args.model),
        ("--calibrate", args.calibrate),
    ):
        if value is not None and not Path(value).is_file():
            raise error(f"{flag} {value!r} is not a file")
    folder = output_folder(args.out)
    try:
        _analyze(
            args,
            folder,
            window=window,
            margin=margin,
            threshold=threshold,
            horizon=horizon,
            error=error,
        )
    finally:
        folder.discard()


def _analyze(args, folder, *, window, margin, threshold, horizon, error) -> None:
    from drake_fdi.calibration import calibrate_threshold
    from drake_fdi.isolation import IsolatorConfig
    from drake_fdi.logs import load_log
    from drake_fdi.model import EnergyModel
    from drake_fdi.offline import analyze_log
    from drake_fdi.plotting import plot_isolation, plot_residual

    plant, is_arm = _robot(args, error)
    try:
        if args.model is not None:
            model = EnergyModel.load(args.model, plant)
        else:
            model = EnergyModel.of_plant(
                plant, _friction(args.friction, plant, is_arm=is_arm, error=error)
            )
        t, x, u, info = load_log(args.log, plant)
        if args.calibrate is not None:
            tc, xc, uc, _ = load_log(args.calibrate, plant)
            threshold = calibrate_threshold(
                plant, tc, xc, uc, model=model, window=window, margin=margin
            )
        isolator = IsolatorConfig() if horizon is None else IsolatorConfig(horizon=horizon)
        result = analyze_log(
            plant,
            t,
            x,
            u,
            model=model,
            window=window,
            threshold=0.02 if threshold is None else threshold,
            isolator=isolator,
            invalid="skip" if args.skip_invalid else "raise",
        )
    except ValueError as e:
        raise error(str(e)) from None
    result.save(folder.file("analysis.npz"))
    plot_residual(result, folder.file("residual.png"), title=f"Energy residual of {args.log}")
    skipped = []
    if plot_isolation(result, folder.file("isolation.png")) is None:
        skipped.append("isolation.png (no fault detected)")
    written = folder.commit(command="drake-fdi analyze " + " ".join(sys.argv[2:]))
    print(
        f"analysed {len(t)} samples ({t[-1] - t[0]:.3g} s); wrote "
        f"{', '.join(str(folder.path / w) for w in written)}"
        + (f"; not written: {', '.join(skipped)}" if skipped else "")
    )
    if info["at_rest"]:
        print(f"joints not in the log, taken at rest: {', '.join(info['at_rest'])}")
    print(result.diagnosis.summary())
