"""``drake-fdi paper``: the paper's Figs. 1–3 and Table I."""

from __future__ import annotations

import sys
from pathlib import Path

from drake_fdi.cli._common import CliError, number, output_folder, use_file_backend

__all__ = ["add_parser", "run"]

NAME = "paper"


def add_parser(sub) -> None:
    """Adds the ``paper`` subcommand.

    Args:
        sub: the ``drake-fdi`` parser's subparsers (``add_subparsers()``).
    """
    paper = sub.add_parser(
        NAME,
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


def run(args) -> None:
    """Runs the subcommand; CliError (one line) for a bad argument or output folder, or
    an experiment whose simulation failed.

    Args:
        args: the parsed command line (``argparse.Namespace``).
    """
    processes = number("--processes", args.processes, low=1, low_open=False, integer=True)
    output_folder(args.out).discard()  # checked before the runs
    use_file_backend()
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
