"""The ``drake-fdi`` command line: one module per subcommand.

    drake-fdi simulate --fault efficiency:joint=1:fraction=0.05 --out out/
    drake-fdi paper --out paper/
    drake-fdi identify nominal/log.npz --out model/
    drake-fdi analyze faulty/log.npz --model model/model.json --out analysis/
    drake-fdi campaign campaign.yaml --out campaign/
    drake-fdi convert nominal/log.npz nominal-bag/

Arguments are parsed and checked before Drake is imported (~1–2 s), so a typo is
reported at once: one line on stderr, exit status 2 (:mod:`drake_fdi.cli._common`).
"""

from __future__ import annotations

import os
import sys

from drake_fdi.cli import analyze, campaign, convert, identify, monitor, paper, play, simulate
from drake_fdi.cli._common import CliError, Parser
from drake_fdi.cli.simulate import parse_fault

__all__ = ["CliError", "main", "make_parser", "parse_fault"]

_COMMANDS = {
    module.NAME: module
    for module in (simulate, paper, identify, analyze, campaign, play, monitor, convert)
}


def make_parser() -> Parser:
    """The ``drake-fdi`` argument parser (every subcommand)."""
    from drake_fdi import __version__

    parser = Parser(
        prog="drake-fdi",
        description="Energy-based actuator fault detection and isolation in Drake.",
    )
    parser.add_argument("--version", action="version", version=f"drake-fdi {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module in _COMMANDS.values():
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of ``drake-fdi``; returns the exit status.

    Args:
        argv: the arguments after the program's name (a list of str); None:
            ``sys.argv[1:]``.

    Returns:
        0, or 2 after printing one line ``drake-fdi: error: ...`` on stderr (a CliError
        or ValueError: a bad argument, input or config). ``--help`` and ``--version``
        exit through SystemExit(0), as argparse does, and ``campaign`` through
        SystemExit(1) when runs failed and SystemExit(130) on Ctrl-C; 141 (a shell's
        code for SIGPIPE) when the reader of its output left, e.g. ``| head``.
    """
    try:
        args = make_parser().parse_args(argv)
        _COMMANDS[args.command].run(args)
        return 0
    except (CliError, ValueError) as e:
        message = " ".join(str(e).split())  # one line
        print(f"drake-fdi: error: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout left (``| head``): no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's flush at exit would raise again
        return 141
