"""``drake-fdi campaign``: a Monte Carlo campaign of randomized runs, with FDI metrics.

Exit status: 0 when every run completed, 1 when some runs failed (their errors in
DIR/metrics.md; ``--accept-failures`` makes it 0), 2 for an error (one line on stderr:
a bad config, a folder another campaign writes, an unreachable scheduler, a full disk).
"""

from __future__ import annotations

import sys
from pathlib import Path

from drake_fdi.cli._common import CliError, number, output_folder, use_file_backend

__all__ = ["add_parser", "run"]

NAME = "campaign"

#: The exit status of a campaign that ran but some of whose runs failed.
RUNS_FAILED = 1

#: The exit status of a campaign interrupted by Ctrl-C (128 + SIGINT).
INTERRUPTED = 130


def add_parser(sub) -> None:
    """Adds the ``campaign`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    camp = sub.add_parser(
        NAME,
        help="Monte Carlo campaign of randomized runs with FDI metrics",
        description="Runs CONFIG's randomized runs (on Dask: a local cluster, or "
        "--scheduler), writes DIR/runs/run-NNNNN.json one by one (a rerun skips what is "
        "done and retries what failed), then DIR/metrics.json, DIR/metrics.md, DIR/roc.png, "
        "DIR/delays.png and DIR/confusion.png. One campaign writes into DIR at a time "
        "(DIR/campaign.lock). Exit status 0: every run completed; 1: some runs failed "
        "(unless --accept-failures); 2: an error. `--print-config` writes a commented "
        "example CONFIG, or with CONFIG every field of it, its defaults filled in.",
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
    camp.add_argument(
        "--connect-timeout",
        default="30",
        metavar="S",
        help="give up connecting to --scheduler after S seconds, in (0, 3600] (default 30)",
    )
    camp.add_argument(
        "--no-workers-timeout",
        default=None,
        metavar="S",
        help="fail when the scheduler has had no workers for S seconds (default: say so "
        "after 30 s and keep waiting)",
    )
    camp.add_argument(
        "--dashboard",
        default=None,
        metavar="ADDRESS",
        help="serve the local cluster's Dask dashboard at ADDRESS (e.g. :8787; default: no "
        "dashboard)",
    )
    camp.add_argument("--runs", default=None, metavar="N", help="override the number of runs")
    camp.add_argument(
        "--max-hours",
        default="24",
        metavar="H",
        help="refuse a campaign estimated to take longer than H hours (default 24)",
    )
    camp.add_argument(
        "--no-retry",
        action="store_true",
        help="keep the runs that failed before (default: a rerun retries them)",
    )
    camp.add_argument(
        "--accept-failures",
        action="store_true",
        help="exit 0 even when some runs failed",
    )
    camp.add_argument(
        "--print-config",
        action="store_true",
        help="print CONFIG with every field, its defaults filled in (without CONFIG: a "
        "commented example) and exit",
    )
    camp.add_argument("--quiet", action="store_true", help="no progress display")


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument, config or folder;
    SystemExit(:data:`RUNS_FAILED`) when some runs failed (unless
    ``--accept-failures``), SystemExit(:data:`INTERRUPTED`) on Ctrl-C.

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    workers = number("--workers", args.workers, low=1, low_open=False, integer=True)
    runs = (
        None
        if args.runs is None
        else number("--runs", args.runs, low=1, low_open=False, integer=True)
    )
    from drake_fdi.campaign.run import MAX_CONNECT_TIMEOUT

    connect_timeout = number(
        "--connect-timeout", args.connect_timeout, low=0, high=MAX_CONNECT_TIMEOUT, high_open=False
    )
    no_workers = (
        None
        if args.no_workers_timeout is None
        else number("--no-workers-timeout", args.no_workers_timeout, low=0)
    )
    max_hours = number("--max-hours", args.max_hours, low=0)
    if args.print_config:
        from drake_fdi.campaign.config import EXAMPLE_CONFIG, campaign_yaml

        if args.config is not None:  # that file's values, every field
            if not Path(args.config).is_file():
                raise CliError(f"CONFIG {args.config!r} is not a file")
            try:
                text = campaign_yaml(args.config)
            except ValueError as e:
                raise CliError(str(e)) from None
        else:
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
            config,
            args.out,
            workers=workers,
            scheduler=args.scheduler,
            progress=not args.quiet,
            retry_failed=not args.no_retry,
            connect_timeout=connect_timeout,
            no_workers_timeout=no_workers,
            max_hours=max_hours,
            dashboard=args.dashboard,
        )
    except ValueError as e:
        raise CliError(str(e)) from None
    except OSError as e:  # one that no step named: still one line
        where = f" {e.filename!r}" if e.filename else ""
        raise CliError(f"--out {args.out!r}:{where} {e.strerror or e}") from None
    except KeyboardInterrupt:
        print(
            f"campaign: interrupted; the runs written into {args.out} are kept: rerun the "
            "same command to resume",
            file=sys.stderr,
        )
        raise SystemExit(INTERRUPTED) from None

    def pct(x):
        return "—" if x is None else f"{100 * x:.1f} %"

    report = Path(args.out) / "metrics.md"
    print(
        f"campaign: {m['runs']} runs ({m['failed']} failed); false alarms "
        f"{pct(m['false_alarm_rate'])} of nominal runs; detected within {m['deadline']:g} s "
        f"{pct(m['detection_rate'])}; isolated right {pct(m['isolation_accuracy'])}; see "
        f"{report}"
    )
    if m["failed"]:
        first = min(m["errors"], key=lambda e: e["index"])
        error = " ".join(str(first["error"]).split())
        print(
            f"campaign: {m['failed']} of {m['runs']} runs failed: first error (run "
            f"{first['index']}): {error}; all in {report} (a rerun retries them"
            + (")" if args.accept_failures else "; --accept-failures exits 0)"),
            file=sys.stderr,
        )
        if not args.accept_failures:
            raise SystemExit(RUNS_FAILED)
