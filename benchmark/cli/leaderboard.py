"""``recallgrid leaderboard``: LEADERBOARD.md and its plots from the score files."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmark.cli.console import console
from benchmark.cli.parsing import existing_dir, fail, new_file


def _check_scores(scores: Path) -> str | None:
    """What is wrong with the score files in ``scores`` (the first problem), or None."""
    files = sorted(scores.glob("*.json")) + sorted(scores.glob("baselines/*/*.json"))
    if not files:
        return f"argument --scores: no score files (*.json) in {scores}"
    for path in files:
        try:
            doc = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            return f"{path}: not a score file: {e}"
        if not isinstance(doc, dict) or not isinstance(doc.get("layouts"), dict):
            return f"{path}: not a score file: no 'layouts' object (expected a summary.json)"
    return None


def run(args: argparse.Namespace) -> int:
    from benchmark.leaderboard import write_leaderboard

    problem = _check_scores(args.scores)
    if problem:
        return fail("recallgrid leaderboard", problem)
    path = write_leaderboard(args.scores, args.output, plots=not args.no_plots)
    console.print(f"wrote {path}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("leaderboard", help="regenerate LEADERBOARD.md from committed score files")
    s.add_argument(
        "--scores",
        type=existing_dir,
        default="leaderboard/scores",
        help="folder of score files (summary.json copies; default: leaderboard/scores)",
    )
    s.add_argument(
        "--output",
        type=new_file,
        default="LEADERBOARD.md",
        help="Markdown file to write, in an existing folder (default: LEADERBOARD.md); the "
        "plots go to leaderboard/plots/ beside it",
    )
    s.add_argument("--no-plots", action="store_true", help="write the page only, no plots")
    s.set_defaults(fn=run)
