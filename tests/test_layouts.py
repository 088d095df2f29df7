from __future__ import annotations

from pathlib import Path

import pytest

from benchmark.maps.layouts import LAYOUT_NAMES, LayoutError, load_layout, parse_layout
from tests.conftest import TINY

LAYOUT_DIR = Path(__file__).parent.parent / "layouts"


@pytest.mark.parametrize("name", LAYOUT_NAMES)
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
