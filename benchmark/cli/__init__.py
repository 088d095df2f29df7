"""The ``recallgrid`` command: one module per command group, each imported only when run.

``score``, ``play``, ``leaderboard``, ``evalsets`` and ``layout`` register their arguments here;
``datasets`` and ``inspect|view|rescore`` parse their own (:mod:`benchmark.cli.datasets`,
:mod:`benchmark.cli.recordings`). Other packages add commands through the ``recallgrid.commands``
entry points: ``train`` is the baselines extra's (``baselines.train``), never imported here.

Every user error is one line on stderr naming what was wrong, and exit code 2
(:mod:`benchmark.cli.parsing`).
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import EntryPoint, entry_points

from benchmark.cli.parsing import Parser, fail, run_reporting

OWN_PARSERS = {
    "datasets": "expert datasets: list, build, download, verify, export",
    "inspect": "list the episodes of a recording; replay or draw one",
    "view": "open a recording in the Rerun viewer",
    "rescore": "recompute the metrics of a recording",
    "train": "train one of the paper's baselines (needs the baselines extra)",
}


def plugin_commands() -> dict[str, EntryPoint]:
    """Commands other installed packages add (the ``recallgrid.commands`` entry points)."""
    return {ep.name: ep for ep in entry_points(group="recallgrid.commands")}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser, with the subcommands that parse their arguments here."""
    from benchmark import __version__
    from benchmark.cli import evalsets, layout, leaderboard, play, score, verify

    p = Parser(
        prog="recallgrid",
        description="RecallGrid: score policies on the evaluation sets, build and fetch expert "
        "datasets, look into episode recordings.",
    )
    p.add_argument(
        "--version",
        action="version",
        version=f"recallgrid {__version__}",
        help="print the recallgrid version and exit",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in (score, verify, play, leaderboard, evalsets, layout):
        group.add_parser(sub)
    for name, helptext in OWN_PARSERS.items():
        sub.add_parser(name, help=helptext, add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``recallgrid`` with ``argv`` (default: the command line); the exit code (130 when
    interrupted with Ctrl-C: one line, no traceback; an interrupted score run resumes with
    ``--resume``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _main(argv)
    except KeyboardInterrupt:
        name = f"recallgrid {argv[0]}" if argv else "recallgrid"
        print(f"{name}: interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str]) -> int:
    if argv and argv[0] == "datasets":
        from benchmark.cli.datasets import main as datasets_main

        return datasets_main(argv[1:])
    if argv and argv[0] in ("inspect", "view", "rescore"):
        from benchmark.cli.recordings import main as recordings_main

        return recordings_main(argv[0], argv[1:])
    if argv and argv[0] in plugin_commands():
        try:
            command = plugin_commands()[argv[0]].load()
        except ImportError as e:
            return fail(f"recallgrid {argv[0]}", f"cannot load its package: {e}")
        return int(command(argv[1:]))
    if argv and argv[0] == "train":
        return fail(
            "recallgrid train", "needs the baselines extra: pip install 'recallgrid[baselines]'"
        )
    args = build_parser().parse_args(argv)
    return run_reporting(f"recallgrid {args.command}", lambda: args.fn(args))


__all__ = ["build_parser", "main"]
