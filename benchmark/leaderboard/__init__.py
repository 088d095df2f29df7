"""The leaderboard: LEADERBOARD.md and its plots, generated from committed score files and the
paper's reported figures (tables are never typed by hand)."""

from __future__ import annotations

from pathlib import Path

from benchmark.leaderboard.page import PAGES, paper_rows, render
from benchmark.leaderboard.scores import (
    ScoreFileError,
    check_score_file,
    load_scores,
    page_layouts,
    score_files,
    seed_stats,
)


def write_leaderboard(scores_dir: Path, output: Path, plots: bool = True) -> Path:
    """Write a leaderboard page (and its plots beside it, in ``leaderboard/plots/``) once every
    score file has been checked: the tables of the one version they hold (-v1 in
    ``leaderboard/scores/v1/``, the archived -v0 in ``leaderboard/scores/``). Raises
    :class:`ScoreFileError` (nothing written) if one is refused, or there is none."""
    from benchmark.leaderboard.plots import plot

    scores = load_scores(scores_dir)
    output.write_text(render(scores))
    if plots:
        for lay in page_layouts(scores):
            plot(scores, lay, output.parent / "leaderboard" / "plots" / f"{lay}.png")
    return output


__all__ = [
    "PAGES",
    "ScoreFileError",
    "check_score_file",
    "load_scores",
    "page_layouts",
    "paper_rows",
    "render",
    "score_files",
    "seed_stats",
    "write_leaderboard",
]
