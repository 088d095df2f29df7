"""``recallgrid leaderboard``: LEADERBOARD.md and its plots from the score files, each checked
before anything is written."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.cli.console import console
from benchmark.cli.parsing import existing_dir, fail, new_file


def run(args: argparse.Namespace) -> int:
    from benchmark.leaderboard import (
        PAGES,
        ScoreFileError,
        load_scores,
        score_files,
        write_leaderboard,
    )

    prog = "recallgrid leaderboard"
    if args.scores is None and args.output is None:  # every page, each from its folder
        pages = [(Path(scores), Path(page)) for scores, page in PAGES]
    else:
        pages = [(args.scores or Path(PAGES[0][0]), args.output or Path(PAGES[0][1]))]
    for scores, _ in pages:
        if not scores.is_dir():
            return fail(prog, f"argument --scores: no such folder: {scores}")
        if not score_files(scores):
            return fail(
                prog,
                f"argument --scores: no score files (*.json, fresh/*.json, baselines/*/*.json) "
                f"in {scores}; nothing to rank",
            )
        try:  # every page's files are checked before any page is written
            load_scores(scores)
        except ScoreFileError as e:
            return fail(prog, f"{e} (see CONTRIBUTING.md)")
    for scores, output in pages:
        console.print(f"wrote {write_leaderboard(scores, output, plots=not args.no_plots)}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("leaderboard", help="regenerate LEADERBOARD.md from committed score files")
    s.add_argument(
        "--scores",
        type=existing_dir,
        default=None,
        help="folder of score files (summary.json copies), every one checked first (full "
        "evaluation sets, current version, sandboxed); default: both pages, "
        "leaderboard/scores/v1 -> LEADERBOARD.md and leaderboard/scores -> LEADERBOARD-v0.md",
    )
    s.add_argument(
        "--output",
        type=new_file,
        default=None,
        help="Markdown file to write, in an existing folder (default: LEADERBOARD.md); the "
        "plots go to leaderboard/plots/ beside it",
    )
    s.add_argument("--no-plots", action="store_true", help="write the page only, no plots")
    s.set_defaults(fn=run)
