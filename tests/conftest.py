"""Shared fixtures: a tiny hand-written layout, maps with chosen values, a local Ray."""

from __future__ import annotations

import numpy as np
import pytest

from benchmark.maps.generator import Map
from benchmark.maps.layouts import Layout, parse_layout

TINY = """\
name: tiny
version: 0
horizon: 12
goal_score: 10
history_length: 3
random_start: false
random_item_values: true
random_item_positions: false
value_scheme: standard
processes: pure_normal
level: 1 5
jackpot: 0 0
pure_normal.sigma: 1
grid:
#####
#S.a#
#.#b#
#a..#
#####
"""


@pytest.fixture
def tiny() -> Layout:
    return parse_layout(TINY, source="tiny.txt")


def make_map(layout: Layout, values: list[float], seed: int = 0) -> Map:
    """A map of ``layout`` with the given current values per type (five types)."""
    board = layout.board
    return Map(
        layout=layout.name,
        layout_version=layout.version,
        seed=seed,
        start_cell=board.start_cell,
        item_cells=board.item_cells.copy(),
        item_types=board.item_types.copy(),
        processes=np.zeros(5, np.int64),
        levels=np.ones(5),
        history=np.arange(5 * layout.history_length, dtype=np.float64).reshape(5, -1),
        values=np.asarray(values, np.float64),
        attempts=1,
    )


@pytest.fixture(scope="module")
def local_ray():
    """A Ray started here for a test module (no network, no dashboard), shut down after it."""
    import os

    ray = pytest.importorskip("ray")
    os.environ.pop("RAY_ADDRESS", None)
    ray.init(num_cpus=2, include_dashboard=False)
    yield ray
    ray.shutdown()
