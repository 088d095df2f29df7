from __future__ import annotations

from pathlib import Path

import pytest

from benchmark.maps.layouts import (
    BUILTIN_LAYOUTS,
    LAYOUT_NAMES,
    LayoutError,
    builtin_key,
    load_layout,
    parse_layout,
)
from tests.conftest import TINY

LAYOUT_DIR = Path(__file__).parent.parent / "layouts"


@pytest.mark.parametrize("name", BUILTIN_LAYOUTS)
def test_layout__print_gives_the_file_back(name):
    text = (LAYOUT_DIR / f"{name}.txt").read_text()
    assert str(parse_layout(text)) == text
    assert str(load_layout(name)) == text


def test_layout__cross_arms_are_equidistant():
    for name in ("cross", "unbalanced_cross"):
        board = load_layout(name).board
        d = board.dist[board.start_cell, board.item_cells]
        assert len(set(d.tolist())) == 1 and len(d) == 4
        # reaching another item always means passing back through the centre
        for i in board.item_cells:
            for j in board.item_cells:
                if i != j:
                    assert (
                        board.dist[i, j]
                        == board.dist[i, board.start_cell] + board.dist[board.start_cell, j]
                    )


def _broken(old: str, new: str) -> str:
    assert old in TINY
    return TINY.replace(old, new, 1)


@pytest.mark.parametrize(
    ("text", "line", "col", "words"),
    [
        (_broken("#S.a#", "#S.x#"), 16, 4, "unknown tile 'x'"),
        (_broken("#a..#", "#a...#"), 18, 6, "ragged row"),
        (_broken("#S.a#", "#..a#"), 15, 1, "no start cell"),
        (_broken("#a..#", "#a#.#").replace("#.#b#", "###b#"), 18, 2, "unreachable"),
        (_broken("horizon: 12\n", ""), 13, 1, "missing header key 'horizon'"),
        (_broken("version: 0\n", "version: 0\nversion: 1\n"), 3, 1, "duplicate key 'version'"),
        (_broken("horizon: 12", "horizon: twelve"), 3, 10, "bad value 'twelve'"),
        (_broken("level: 1 5", "level: 5 1"), 11, 8, "low <= high"),
        (_broken("random_start: false", "random_start: maybe"), 6, 15, "'true' or 'false'"),
        (
            _broken("pure_normal.sigma: 1\n", "pure_normal.sigma: 1\ngbm.mu: 0\n"),
            14,
            1,
            "unknown header key",
        ),
        (_broken("processes: pure_normal", "processes: brownian"), 10, 1, "unknown process"),
        (
            _broken("processes: pure_normal", "processes: pure_normal pure_normal"),
            10,
            1,
            "process 'pure_normal' listed twice",
        ),
    ],
)
def test_parse__malformed_file_names_path_line_and_column(text, line, col, words):
    with pytest.raises(LayoutError) as err:
        parse_layout(text, source="bad.txt")
    assert (err.value.path, err.value.line, err.value.col) == ("bad.txt", line, col)
    assert words in str(err.value)
    assert str(err.value).startswith(f"bad.txt:{line}:{col}: ")


def test_load_layout__unknown_name_lists_the_choices():
    with pytest.raises(FileNotFoundError, match="maze"):
        load_layout("labyrinth")


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_layout__each_version_is_its_own_key(name):
    """A bare name is -v0; ``-v1`` names the calibrated version, which keeps -v0's grid size,
    items, start rule, horizon and goal."""
    v0, v1 = load_layout(name), load_layout(f"{name}-v1")
    assert (v0.key, v0.version, v1.key, v1.version) == (name, 0, f"{name}-v1", 1)
    assert load_layout(f"{name}-v0").key == name and builtin_key(name.replace("_", "-")) == name
    assert builtin_key(f"{name.upper()}_V1") == f"{name}-v1" and builtin_key(f"{name}-v9") is None
    assert (v1.horizon, v1.goal_score, v1.random_start, v1.value_scheme) == (
        v0.horizon, v0.goal_score, v0.random_start, v0.value_scheme
    )  # fmt: skip
    assert sorted(v1.board.item_types.tolist()) == sorted(v0.board.item_types.tolist())
    assert v1.board.walls.tolist() == v0.board.walls.tolist()


def test_layout_v1__greedy_falls_inside_the_papers_figures():
    """The -v1 value parameters hold what scripts/calibrate_v1.py fitted them for: greedy's
    speed wrt optimal and rewards on each -v1 evaluation set lie within 1.96 standard errors
    (of our 160 maps) of the paper's greedy figures."""
    import csv
    import importlib.resources

    import numpy as np

    from benchmark.experts.rollout import greedy_batch, run_batch
    from benchmark.scoring.evalsets import load_evalset

    path = importlib.resources.files("benchmark") / "data" / "reference" / "paper_tables.csv"
    paper = {
        r["layout"]: (float(r["speed_wrt_optimal"]), float(r["rewards_per_episode"]))
        for r in csv.DictReader(path.read_text().splitlines())
        if r["method"] == "Greedy"
    }
    for name in LAYOUT_NAMES:
        ev = load_evalset(f"{name}-v1")
        run = run_batch(ev.layout, ev.maps, greedy_batch)
        speed = np.where(run.success, np.array(ev.optimal_lengths) / run.lengths, 0.0)
        for ours, want in zip((speed, run.returns), paper[name], strict=True):
            assert abs(ours.mean() - want) <= 1.96 * ours.std() / np.sqrt(len(ours)), (name, want)
