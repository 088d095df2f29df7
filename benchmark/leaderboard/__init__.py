"""The leaderboard: LEADERBOARD.md and its plots, generated from committed score files and the
paper's reported figures (tables are never typed by hand)."""

from __future__ import annotations

from pathlib import Path

from benchmark.leaderboard.page import paper_rows, render
from benchmark.leaderboard.scores import (
    ScoreFileError,
    check_score_file,
    load_scores,
    score_files,
    seed_stats,
)
from benchmark.maps.layouts import LAYOUT_NAMES


def write_leaderboard(scores_dir: Path, output: Path, plots: bool = True) -> Path:
    """Write LEADERBOARD.md (and the plots beside it, in ``leaderboard/plots/``) once every
    score file has been checked; raises :class:`ScoreFileError` (nothing written) if one is
    refused or there is none."""
    from benchmark.leaderboard.plots import plot

    scores = load_scores(scores_dir)
    output.write_text(render(scores))
    if plots:
        for lay in LAYOUT_NAMES:
            plot(scores, lay, output.parent / "leaderboard" / "plots" / f"{lay}.png")
    return output


__all__ = [
    "ScoreFileError",
    "check_score_file",
    "load_scores",
    "paper_rows",
    "render",
    "score_files",
    "seed_stats",
    "write_leaderboard",
]
