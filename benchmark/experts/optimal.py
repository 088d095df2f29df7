"""The optimal expert: the exact shortest plan from full information (privileged, a reference).

It reads the map's hidden values, so it is a reference, never a submission; it reports the item
its plan heads for as its subgoal. :func:`optimal_plans` solves many maps at once (datasets).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.constants import MAX_ITEMS, SUBGOAL_NONE
from benchmark.core import solver
from benchmark.core.solver import Plan, solve
from benchmark.experts.greedy import cells as _cells
from benchmark.maps.generator import Map
from benchmark.maps.layouts import Layout


def optimal_plan(layout: Layout, m: Map) -> Plan:
    """The exact shortest plan of map ``m`` from its start (full information)."""
    plan = solve(
        layout.board.move,
        m.item_cells,
        m.item_values(),
        layout.goal_score,
        pos=m.start_cell,
        start=m.start_cell,
        max_steps=layout.horizon,
    )
    if plan is None:
        raise ValueError(f"map seed {m.seed} of {layout.name!r}: the goal is unreachable")
    return plan


@dataclass
class Plans:
    """The optimal plans of a batch of maps, padded: plan ``b`` is ``actions[b, :lengths[b]]``."""

    actions: np.ndarray  # (B, W) int64, 0 past the plan
    picks: np.ndarray  # (B, W) int64: item picked up by each step, -1 for none
    subgoals: np.ndarray  # (B, W) int64: as plan_subgoals(picks), SUBGOAL_NONE past the plan
    lengths: np.ndarray  # (B,) int64


def optimal_plans(layout: Layout, maps: Sequence[Map], threads: int = 1) -> Plans:
    """``[optimal_plan(layout, m) for m in maps]``, the same plans to the action, batched
    (the datasets' fast path; :func:`optimal_plan` is the reference it is tested against).

    The solver's breadth-first search visits (cell, items collected) states in an order that
    depends only on the start cell and the item cells, never on the values: these decide only
    which state found first ends the search. So maps are grouped by (start, item cells) and each
    group is searched once, as deep as its last map needs, every map taking the first state found
    that reaches its goal, which is the state where :func:`benchmark.core.solver.solve` would stop.
    With ``threads`` > 1 the groups are shared out between threads (the search runs without
    the GIL).
    """
    board = layout.board
    n = board.num_items
    if n > MAX_ITEMS:
        raise ValueError(f"the solver handles at most {MAX_ITEMS} items, got {n}")
    if not maps:
        empty = np.zeros((0, layout.horizon + 1), np.int64)
        return Plans(empty, empty.copy(), empty.copy(), np.zeros(0, np.int64))
    starts = np.array([m.start_cell for m in maps], np.int64)
    cells = np.array([m.item_cells for m in maps], np.int64).reshape(len(maps), n)
    keys, group = np.unique(np.column_stack([starts, cells]), axis=0, return_inverse=True)
    group = group.reshape(-1)
    order = np.argsort(group, kind="stable")
    bounds = np.searchsorted(group[order], np.arange(len(keys) + 1))
    cell_item = np.full((len(keys), board.num_cells), -1, np.int64)
    for g, key in enumerate(keys):
        cell_item[g, key[1:]] = np.arange(n)
    values = np.array([m.item_values() for m in maps], np.float64).reshape(len(maps), n)
    width = layout.horizon + 1
    out = Plans(
        actions=np.zeros((len(maps), width), np.int64),
        picks=np.full((len(maps), width), -1, np.int64),
        subgoals=np.full((len(maps), width), SUBGOAL_NONE, np.int64),
        lengths=np.full(len(maps), -1, np.int64),
    )
    group_start = keys[:, 0].copy()

    def search(groups: np.ndarray) -> None:
        # Each call has its own search buffers and writes only the rows of its own maps.
        sub_bounds = np.concatenate([[0], np.cumsum(bounds[groups + 1] - bounds[groups])])
        members = np.concatenate([order[bounds[g] : bounds[g + 1]] for g in groups])
        solver.solve_groups_from_start(
            board.move,
            cell_item[groups],
            group_start[groups],
            values,
            float(layout.goal_score),
            members,
            sub_bounds,
            int(layout.horizon),
            out.actions,
            out.picks,
            out.subgoals,
            out.lengths,
        )

    shares = [np.arange(i, len(keys), threads) for i in range(min(threads, len(keys)))]
    if len(shares) == 1:
        search(shares[0])
    else:
        with ThreadPoolExecutor(len(shares)) as pool:
            list(pool.map(search, shares))
    if (out.lengths < 0).any():
        seed = maps[int(np.argmax(out.lengths < 0))].seed
        raise ValueError(f"map seed {seed} of {layout.name!r}: the goal is unreachable")
    return out


class OptimalExpert:
    """Follows the exact shortest plan to the goal, computed from the hidden values.

    Privileged: the scorer hands it the map (``reset(..., info={"map": m})``) because it needs
    the hidden values; it is listed for reference only. If the observed state ever departs from
    the plan, it re-plans exactly from there (recall included).
    """

    name = "optimal"
    privileged = True

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._map: Map | None = None
        self._plan: Plan | None = None
        self._k = 0
        self._expected: int | None = None

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        if not info or "map" not in info:
            raise ValueError("the optimal expert is privileged: reset it with info={'map': Map}")
        self._map = info["map"]
        self._replan(observation)

    def _replan(self, observation: dict[str, np.ndarray]) -> None:
        assert self._map is not None
        cols = self.layout.board.cols
        pos = int(_cells(np.asarray(observation["position"]), cols))
        collected = ~np.asarray(observation["items_present"], bool)
        steps_left = self.layout.horizon - int(np.asarray(observation["steps"]).reshape(-1)[0])
        self._plan = solve(
            self.layout.board.move,
            self._map.item_cells,
            self._map.item_values(),
            self.layout.goal_score,
            pos=pos,
            start=self._map.start_cell,
            collected=collected,
            max_steps=max(steps_left, 0),
        )
        self._k = 0
        self._expected = pos

    def act(self, observation: dict[str, np.ndarray]) -> int:
        cols = self.layout.board.cols
        pos = int(_cells(np.asarray(observation["position"]), cols))
        if self._plan is None or pos != self._expected or self._k >= len(self._plan):
            self._replan(observation)
        if self._plan is None or len(self._plan) == 0:
            return 0
        a = int(self._plan.actions[self._k])
        self._k += 1
        self._expected = (
            self._map.start_cell if a == 4 else int(self.layout.board.move[pos, a])  # type: ignore[union-attr]
        )
        return a

    def subgoal(self) -> int:
        """The item that the plan's last action was heading for."""
        if self._plan is None:
            return SUBGOAL_NONE
        picks = self._plan.picks[max(self._k - 1, 0) :]
        nxt = picks[picks >= 0]
        return int(nxt[0]) if len(nxt) else SUBGOAL_NONE
