"""``drake-fdi analyze``: the monitor on a recorded log."""

from __future__ import annotations

import argparse
from pathlib import Path

from drake_fdi.cli._common import CliError, command_line, number, output_folder, use_file_backend
from drake_fdi.cli._logs import (
    LOG_HELP,
    add_log_arguments,
    check_bag_flags,
    check_log_path,
    describe_log,
    friction_model,
    input_files,
    load_model,
    log_error,
    read_log,
    robot,
)

__all__ = ["add_parser", "run"]

NAME = "analyze"
#: The files it writes into --out.
OUTPUTS = ("analysis.npz", "residual.png", "isolation.png")
#: The constant threshold (J) without --threshold or --calibrate.
DEFAULT_THRESHOLD = 0.02


def add_parser(sub) -> None:
    """Adds the ``analyze`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    analyze = sub.add_parser(
        NAME,
        help="run the monitor on a log: detection, isolation, magnitudes",
        description="Runs residual -> threshold -> detection -> isolation -> "
        "identification on a log with the blocks' kernels. Writes DIR/analysis.npz (every "
        "signal, as drake_fdi.SimulationResult), DIR/residual.png and, once a fault was "
        "detected, DIR/isolation.png; prints the threshold it used and the diagnosis.",
        epilog=LOG_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_log_arguments(analyze)
    analyze.add_argument("--model", metavar="FILE", help="an identified model (model.json)")
    analyze.add_argument(
        "--friction",
        default=None,
        metavar="PRIOR",
        help="without --model: the friction model (as for identify)",
    )
    analyze.add_argument(
        "--threshold",
        default=None,
        metavar="TH",
        help=f"constant threshold (J), default {DEFAULT_THRESHOLD:g}; or a calibration "
        "file (calibration.json, as drake-fdi campaign's commissioning writes)",
    )
    analyze.add_argument(
        "--calibrate",
        default=None,
        metavar="NOMINAL",
        help="calibrate the threshold on this nominal log instead (written to "
        "DIR/calibration.json, for --threshold here and in drake-fdi monitor)",
    )
    analyze.add_argument(
        "--false-alarm-rate",
        default=None,
        metavar="A",
        help="with --calibrate: the floor for a false-alarm rate A per run of the "
        "calibration log's length (or of --rate-per S), from the tail of its window "
        "maxima; default 0.01",
    )
    analyze.add_argument(
        "--rate-per",
        default=None,
        metavar="S",
        help="with --calibrate: the run duration (s) the false-alarm rate is per, e.g. "
        "3600 for a rate per hour; default the calibration log's length",
    )
    analyze.add_argument(
        "--margin",
        default=None,
        metavar="M",
        help="with --calibrate: th = M x max |r_E| on it instead of a false-alarm rate "
        "(the rule before 0.4)",
    )
    analyze.add_argument(
        "--horizon", default=None, metavar="T_F", help="isolation horizon (s), default 2"
    )
    analyze.add_argument(
        "--model-band",
        default="auto",
        choices=("auto", "on", "off"),
        help="the identified model's error band on top of the threshold: auto (default) "
        "when the calibration says what the floor covers (--calibrate, or a calibration "
        "file with model_error_covered): a constant --threshold stays constant; on: "
        "always; off: never",
    )
    analyze.add_argument(
        "--skip-invalid",
        action="store_true",
        help="skip NaN/inf stretches (reported) instead of refusing the log",
    )


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or input file.

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    window = number("--window", args.window, low=0)
    margin = None if args.margin is None else number("--margin", args.margin, low=1, low_open=False)
    rate = (
        None
        if args.false_alarm_rate is None
        else number("--false-alarm-rate", args.false_alarm_rate, low=0, high=0.5, high_open=False)
    )
    per = None if args.rate_per is None else number("--rate-per", args.rate_per, low=0, high=1e7)
    if margin is not None and rate is not None:
        raise CliError("--margin and --false-alarm-rate: give one of them")
    threshold = _threshold(args.threshold)
    horizon = None if args.horizon is None else number("--horizon", args.horizon, low=0)
    if threshold is not None and args.calibrate is not None:
        raise CliError("--threshold and --calibrate: give one of them")
    if args.model is not None and args.friction is not None:
        raise CliError("--model and --friction: give one of them (a model holds its friction)")
    for flag, value in (
        ("LOG", args.log),
        ("--model", args.model),
        ("--calibrate", args.calibrate),
    ):
        if value is not None and flag != "--model":
            check_log_path(flag, value)  # a file, or a ROS 2 bag's folder
        elif value is not None and not Path(value).is_file():
            raise CliError(f"{flag} {value!r} is not a file")
    check_bag_flags(args, [args.log, args.calibrate])
    folder = output_folder(
        args.out,
        inputs=[f for v in (args.log, args.model, args.calibrate) if v for f in input_files(v)]
        + ([args.threshold] if not isinstance(threshold, float | None) else []),
        outputs=OUTPUTS,
    )
    use_file_backend()
    with folder:  # a failed run leaves --out as it was
        _analyze(
            args,
            folder,
            window=window,
            margin=margin,
            rate=(rate, per),
            threshold=threshold,
            horizon=horizon,
        )


def _analyze(args, folder, *, window, margin, rate, threshold, horizon) -> None:
    from drake_fdi.calibration import ThresholdCalibration, calibrate_threshold
    from drake_fdi.config import MonitorConfig
    from drake_fdi.isolation import IsolatorConfig
    from drake_fdi.model import EnergyModel
    from drake_fdi.offline import analyze_log
    from drake_fdi.plotting import plot_isolation, plot_residual

    plant, is_arm = robot(args)
    if args.model is not None:
        model = load_model(args.model, plant, args)
    else:
        model = EnergyModel.of_plant(plant, friction_model(args.friction, plant, is_arm=is_arm))
    t, x, u, info = read_log(args.log, plant, args)
    read = [describe_log(args.log, info)]
    if args.calibrate is not None:
        tc, xc, uc, calibration_info = read_log(args.calibrate, plant, args)
        read.append(describe_log(args.calibrate, calibration_info))
        try:
            threshold = calibrate_threshold(
                plant,
                tc,
                xc,
                uc,
                model=model,
                window=window,
                margin=margin,
                false_alarm_rate=rate[0],
                rate_duration=rate[1],
            )
        except ValueError as e:  # name the file, not the function
            message = str(e).removeprefix("calibrate_threshold: ")
            raise CliError(f"--calibrate {args.calibrate!r}: {message}") from None
        band = _calibrated_band(threshold, args.calibrate)
        threshold.save(folder.file("calibration.json"))  # for --threshold, drake-fdi monitor
    elif isinstance(threshold, ThresholdCalibration):
        band = _calibrated_band(threshold, args.threshold).replace(
            "threshold: calibrated on", "threshold: --threshold", 1
        )
    elif threshold is not None:
        band = f"threshold: th = {threshold:g} J (constant, --threshold)"
    else:
        threshold = DEFAULT_THRESHOLD
        band = (
            f"threshold: th = {threshold:g} J (constant, the default: --threshold TH or "
            "--calibrate NOMINAL sets it)"
        )
    try:
        isolator = IsolatorConfig() if horizon is None else IsolatorConfig(horizon=horizon)
        isolator.validate()
    except ValueError as e:
        message = str(e)
        raise CliError("--" + message if message.startswith("horizon") else message) from None
    try:
        result = analyze_log(
            plant,
            t,
            x,
            u,
            model=model,
            window=window,
            threshold=threshold,
            isolator=isolator,
            invalid="skip" if args.skip_invalid else "raise",
            config=MonitorConfig(model_band=args.model_band),
        )
    except ValueError as e:
        raise log_error("LOG", args.log, e) from None
    result.save(folder.file("analysis.npz"))
    plot_residual(result, folder.file("residual.png"), title=f"Energy residual of {args.log}")
    skipped = []
    if plot_isolation(result, folder.file("isolation.png")) is None:
        skipped.append("isolation.png (no fault detected)")
    written = folder.commit(command=command_line(NAME))
    print("\n".join(read))
    print(
        f"analysed {len(t)} samples ({t[-1] - t[0]:.3g} s); wrote "
        f"{', '.join(str(folder.path / w) for w in written)}"
        + (f"; not written: {', '.join(skipped)}" if skipped else "")
    )
    print(band + _model_band(result, model, args.model_band))
    print(result.diagnosis.summary())


def _threshold(text):
    """None, a number (J) or a calibration file's :class:`ThresholdCalibration`."""
    if text is None:
        return None
    if text.endswith(".json") or Path(text).is_file():
        from drake_fdi.calibration import ThresholdCalibration

        if not Path(text).is_file():
            raise CliError(f"--threshold {text!r} is not a file")
        try:
            return ThresholdCalibration.load(text)
        except ValueError as e:
            raise CliError(f"--threshold {text!r}: {e}") from None
    # a floor of 1e300 J masks every fault: the plausible range of a calibration file's
    return number("--threshold", text, low=0, high=1e6, high_open=False)


def _model_band(result, model, mode) -> str:
    """What the threshold line adds about the model-error band: whether it applied, and
    the range the threshold then ran over."""
    if getattr(model, "uncertainty", None) is None:
        return ""
    band = result.metadata.get("model_band")
    if band is None:
        why = "--model-band off" if mode == "off" else "no calibration says what the floor covers"
        return f"; model band: off ({why}; --model-band on adds it)"
    import numpy as np

    th = np.asarray(result.data["threshold"], dtype=float)
    th = th[np.isfinite(th)]
    spread = (
        f"; th ran {th.min():.4g}-{th.max():.4g} J (median {np.median(th):.4g} J)"
        if len(th)
        else ""
    )
    return (
        f"; model band: {band['sigmas']:g} x max(0, s - s0), s0 = {band['covered']:.4g} J" + spread
    )


def _calibrated_band(calibration, path) -> str:
    """The line that says what threshold --calibrate found."""
    covered = "max |r_E|" if calibration.quantile == 1.0 else f"{calibration.quantile:g}-quantile"
    line = (
        f"threshold: calibrated on {path}: th = {calibration.margin:.4g} × {covered} "
        f"{calibration.covered:.4g} J = {calibration.floor:.4g} J"
    )
    if any(calibration.speed_gain):
        gains = ", ".join(f"{k:.4g}" for k in calibration.speed_gain)
        line += f" + ∫|q̇|ᵀk over the window, k = [{gains}] J/rad"
    if calibration.false_alarm_rate:
        line += f"; {calibration.describe_rate()}"
    return line
