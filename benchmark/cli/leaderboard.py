"""``recallgrid leaderboard``: LEADERBOARD.md and its plots from the score files."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.cli.console import console


def run(args: argparse.Namespace) -> int:
    from benchmark.leaderboard import write_leaderboard

    path = write_leaderboard(Path(args.scores), Path(args.output), plots=not args.no_plots)
    console.print(f"wrote {path}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("leaderboard", help="regenerate LEADERBOARD.md from committed score files")
    s.add_argument("--scores", default="leaderboard/scores")
    s.add_argument("--output", default="LEADERBOARD.md")
    s.add_argument("--no-plots", action="store_true")
    s.set_defaults(fn=run)
