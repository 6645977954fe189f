"""``drake-fdi campaign``: a Monte Carlo campaign of randomized runs, with FDI metrics."""

from __future__ import annotations

import sys
from pathlib import Path

from drake_fdi.cli._common import CliError, number, output_folder, use_file_backend

__all__ = ["add_parser", "run"]

NAME = "campaign"


def add_parser(sub) -> None:
    camp = sub.add_parser(
        NAME,
        help="Monte Carlo campaign of randomized runs with FDI metrics",
        description="Runs CONFIG's randomized runs (on Dask: a local cluster, or "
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


def run(args) -> None:
    workers = number("--workers", args.workers, low=1, low_open=False, integer=True)
    runs = (
        None
        if args.runs is None
        else number("--runs", args.runs, low=1, low_open=False, integer=True)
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
    output_folder(args.out).discard()  # checked before the runs
    use_file_backend()
    from dataclasses import replace

    from drake_fdi.campaign import load_campaign, run_campaign

    try:
        config = load_campaign(args.config)
        if runs is not None:
            config = replace(config, runs=runs)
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
