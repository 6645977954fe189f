"""``drake-fdi identify``: the monitor's model from a nominal log."""

from __future__ import annotations

import argparse
import json

from drake_fdi.cli._common import CliError, command_line, number, output_folder, use_file_backend
from drake_fdi.cli._logs import (
    LOG_HELP,
    add_log_arguments,
    check_bag_flags,
    check_log_path,
    describe_log,
    friction_model,
    input_files,
    log_error,
    read_log,
    robot,
)

__all__ = ["add_parser", "run"]

NAME = "identify"
#: The files it writes into --out.
OUTPUTS = ("model.json", "identification.json", "identification.png")


def add_parser(sub) -> None:
    """Adds the ``identify`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    ident = sub.add_parser(
        NAME,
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
    add_log_arguments(ident)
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
    ident.add_argument(
        "--balances",
        default="energy",
        choices=("energy", "energy,momentum"),
        help="the balances fitted: energy (default), or energy,momentum: the momentum "
        "balance of every joint too, which pins the model joint by joint (what the "
        "momentum observer needs; on the shared Panda run it also halved the energy "
        "residual's largest value on later data)",
    )


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or input file.

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    window = number("--window", args.window, low=0)
    block = number("--block", args.block, low=0)
    if block < window:
        raise CliError(
            f"--block {args.block} must be at least --window {args.window} (a "
            "cross-validation block holds whole windows)"
        )
    mass_error = number("--prior-mass-error", args.prior_mass_error, low=-1, high=1)
    friction_error = number("--prior-friction-error", args.prior_friction_error, low=-1, high=1)
    check_log_path("LOG", args.log)  # a file, or a ROS 2 bag's folder
    check_bag_flags(args, [args.log])
    folder = output_folder(args.out, inputs=input_files(args.log), outputs=OUTPUTS)
    use_file_backend()
    with folder:  # a failed run leaves --out as it was
        _identify(
            args,
            folder,
            window=window,
            block=block,
            mass_error=mass_error,
            friction_error=friction_error,
        )


def _identify(args, folder, *, window, block, mass_error, friction_error) -> None:
    from drake_fdi._validation import as_log
    from drake_fdi.calibration import require_motion
    from drake_fdi.energy import EnergyBalance
    from drake_fdi.identification import identify_energy_model
    from drake_fdi.model import EnergyModel
    from drake_fdi.plotting import plot_identification

    plant, is_arm = robot(args)
    prior = EnergyModel.prior(
        plant,
        friction_model(args.friction, plant, is_arm=is_arm),
        mass_error=mass_error,
        friction_error=friction_error,
    )
    t, x, u, info = read_log(args.log, plant, args)
    try:
        t, x, u = as_log(t, x, u, nx=x.shape[1], nu=u.shape[1])
        # identify_energy_model itself fails obscurely on a log at rest: check it here
        require_motion(t, x, plant.num_positions(), who=f"LOG {args.log!r}", what="the log")
        model = identify_energy_model(
            plant,
            t,
            x,
            u,
            prior=prior,
            window=window,
            block=block,
            balances=tuple(args.balances.split(",")),
        )
    except ValueError as e:
        raise log_error("LOG", args.log, e) from None
    model.save(folder.file("model.json"))
    folder.file("identification.json").write_text(
        json.dumps(model.report, indent=2, default=float) + "\n", encoding="utf-8"
    )
    residuals = {
        "prior": EnergyBalance(plant, prior).residual(t, x, u, window=window),
        "identified": EnergyBalance(plant, model).residual(t, x, u, window=window),
    }
    plot_identification(t, residuals, block=block, path=folder.file("identification.png"))
    written = folder.commit(command=command_line(NAME))
    print(describe_log(args.log, info))
    print(f"wrote {', '.join(str(folder.path / w) for w in written)}")
    print("\n".join(_summary(model.report)))
    for k, fold in enumerate(model.report["folds"]):
        print(
            f"fold {k}: held-out residual std {fold['heldout_std']:.3g} J, max "
            f"{fold['heldout_max']:.3g} J (prior model: std {fold['prior_heldout_std']:.3g} J, "
            f"max {fold['prior_heldout_max']:.3g} J)"
        )


def _summary(report) -> list[str]:
    """What the identification found: its residual on the log, on held-out data, and
    how many parameter directions the log excited."""
    fit, prior, heldout = report["fit"], report["prior"], report["heldout"]
    excitation = report["excitation"]
    momentum = report.get("momentum")
    lines = []
    if momentum:
        held = ", ".join(f"{v:.3g}" for v in momentum["heldout_std_by_joint"])
        prior_m = ", ".join(f"{v:.3g}" for v in momentum["prior_heldout_std_by_joint"])
        lines.append(
            f"momentum balance: held-out residual std per joint [{held}] N m s (prior "
            f"model: [{prior_m}])"
        )
    return [
        f"fit: residual std {fit['std']:.3g} J, max {fit['max']:.3g} J over "
        f"{fit['windows']} windows (prior model: std {prior['std']:.3g} J, max "
        f"{prior['max']:.3g} J)",
        f"held out: residual std {heldout['std']:.3g} J, max {heldout['max']:.3g} J over "
        f"{heldout['windows']} windows (each fold fitted on the other's blocks: what to "
        "expect on new data of this motion)",
        f"excitation: rank {excitation['rank']} of {excitation['parameters']} parameters "
        f"(condition number {excitation['condition_number']:.3g})",
        *lines,
    ]
