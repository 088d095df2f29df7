"""The greedy expert: heads for the nearest item still on the board, never recalls.

It sees only the observation and reports the item it heads for as its subgoal (the policy
protocol of :mod:`benchmark.policies.protocol`); :func:`greedy_choice` is the same rule for a
batch of states (datasets, rollouts).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmark.constants import SUBGOAL_NONE
from benchmark.maps.layouts import Layout

_BIG = np.iinfo(np.int64).max // 4


def greedy_choice(
    layout: Layout, pos: np.ndarray, item_cells: np.ndarray, present: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy actions and targets for a batch: (B,) actions, (B,) target items (-1: none left).

    The target is the nearest present item by shortest-path distance (lowest index on ties);
    the action is the first move of a shortest path to it (lowest action on ties). A shortest
    path to the nearest item never crosses another present item, which would be nearer.
    """
    board = layout.board
    d = board.dist[pos[:, None], item_cells]  # (B, N)
    d = np.where(present & (d >= 0), d, _BIG)
    target = np.argmin(d, axis=1)
    none_left = d[np.arange(len(pos)), target] == _BIG
    nxt = board.move[pos]  # (B, 4)
    tcell = item_cells[np.arange(len(pos)), target]
    nd = board.dist[nxt, tcell[:, None]]  # (B, 4)
    nd = np.where(nd >= 0, nd, _BIG)
    actions = np.argmin(nd, axis=1)
    return np.where(none_left, 0, actions), np.where(none_left, -1, target)


def cells(positions: np.ndarray, cols: int) -> np.ndarray:
    """Flat cell indices of (..., 2) (row, col) positions."""
    return positions[..., 0] * cols + positions[..., 1]


class GreedyExpert:
    """Always heads by a shortest route for the closest item still on the board; never recalls."""

    name = "greedy"
    privileged = False

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._subgoal = SUBGOAL_NONE

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        self._subgoal = SUBGOAL_NONE

    def act(self, observation: dict[str, np.ndarray]) -> int:
        cols = self.layout.board.cols
        pos = cells(np.asarray(observation["position"]), cols)[None]
        item_cells = cells(np.asarray(observation["item_positions"]), cols)[None]
        present = np.asarray(observation["items_present"], bool)[None]
        actions, targets = greedy_choice(self.layout, pos, item_cells, present)
        self._subgoal = int(targets[0])
        return int(actions[0])

    def subgoal(self) -> int:
        """The item index it is heading for."""
        return self._subgoal

    # The batched protocol: one call a step for every map of a lockstep run.

    def reset_batch(self, observations: dict[str, np.ndarray], info: Any = None) -> None:
        self._subgoals = np.full(len(observations["position"]), SUBGOAL_NONE, np.int64)

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        cols = self.layout.board.cols
        pos = cells(np.asarray(observations["position"]), cols)
        item_cells = cells(np.asarray(observations["item_positions"]), cols)
        present = np.asarray(observations["items_present"], bool)
        actions, self._subgoals = greedy_choice(self.layout, pos, item_cells, present)
        return actions

    def subgoal_batch(self) -> np.ndarray:
        return self._subgoals
