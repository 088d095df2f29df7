"""A belief planner: value predictions from the histories, hindsight optimisation over scenarios.

Beliefs. Each unknown type's history is fitted by maximum likelihood under each of the four value
processes of :mod:`benchmark.maps.values`; the fits are weighted by BIC and their one-step-ahead
predictions mixed (:func:`predict`). A revealed type's value is exact.

Acting. At a decision point (the start, and after each pickup or recall) the planner draws ``K``
scenarios of the current values from the beliefs, conditioned on what the generator guarantees
(:func:`sample_scenarios`), and computes, for each scenario, the exact number of steps to the goal
from every state (cell, items collected), recall included (:func:`cost_to_go`, the same search
as :func:`benchmark.core.solver.solve`, run backwards from the goal). It then picks the next item to
go for, directly or after a recall, that minimises the mean over scenarios of (steps to that item
+ steps to the goal after its pickup), and walks to it. Only the path up to the next pickup is
costed honestly; after it, each scenario is solved in hindsight. That is what makes going to an
arm and recalling after a low reveal look right on the unbalanced cross, where a plain per-step
hindsight planner, which believes it already knows the jackpot, would wait at the start.

The planner reads nothing but the observation and the public layout; it seeds its scenario
sampling from the first observation (:func:`benchmark.core.observation.observation_seed`), so it
can be scored like any submission and its scores are reproducible.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from benchmark.constants import NUM_TYPES, SUBGOAL_NONE, SUBGOAL_RECALL
from benchmark.core.interface import observation_seed
from benchmark.experts.beliefs import Prediction, predict, sample_scenarios
from benchmark.experts.per_row import PerRow
from benchmark.maps.layouts import Layout

_RECALL = 4
_INF = 1 << 30
# ----------------------------------------------------------------------------------------------
# Exact cost-to-go


@dataclass(frozen=True)
class Graph:
    """A layout's reachable cells, compacted, with the reverse move edges (self-loops dropped)."""

    cells: np.ndarray  # (C,) flat cell of each compact cell
    index: np.ndarray  # (rows * cols,) compact index of each flat cell, -1 if unreachable
    move: np.ndarray  # (C, 4) compact cell each move leads to
    rev_ptr: np.ndarray  # (C + 1,) CSR offsets: predecessors of compact cell c
    rev_src: np.ndarray  # (E,) compact predecessor cells

    @classmethod
    def of(cls, layout: Layout) -> Graph:
        board = layout.board
        seen = {int(board.start_cell)}
        todo = deque(seen)
        while todo:
            c = todo.popleft()
            for c2 in board.move[c].tolist():
                if c2 not in seen:
                    seen.add(c2)
                    todo.append(c2)
        cells = np.array(sorted(seen), np.int64)
        index = np.full(board.num_cells, -1, np.int64)
        index[cells] = np.arange(len(cells))
        move = index[board.move[cells]]
        preds: list[list[int]] = [[] for _ in cells]
        for c in range(len(cells)):
            for c2 in sorted(set(move[c].tolist()) - {c}):
                preds[c2].append(c)
        rev_ptr = np.zeros(len(cells) + 1, np.int64)
        rev_ptr[1:] = np.cumsum([len(p) for p in preds])
        rev_src = np.array([c for p in preds for c in p], np.int64)
        return cls(cells, index, move, rev_ptr, rev_src)


def mask_sums(item_values: np.ndarray) -> np.ndarray:
    """(..., 2^N) the summed value of every set of collected items, for (..., N) item values."""
    n = item_values.shape[-1]
    bits = (np.arange(1 << n)[:, None] >> np.arange(n)[None, :]) & 1  # (2^N, N)
    return item_values @ bits.T.astype(np.float64)


def cost_to_go(
    graph: Graph, item_cells: np.ndarray, item_values: np.ndarray, goal: float
) -> np.ndarray:
    """(K, 2^N, C) int32: fewest steps without recall to the goal from each (mask, compact cell).

    ``item_cells`` (N,) are compact cells; ``item_values`` (K, N) one row per scenario. States
    that cannot be occupied (an item's cell with that item uncollected) and states that cannot
    reach the goal hold ``2^30``. With recall, the cost of state ``s`` is
    ``min(cost[s], 1 + cost[0, start])``: a recall is only ever worth making at once.
    """
    item_values = np.atleast_2d(np.asarray(item_values, np.float64))
    cell_item = np.full(len(graph.cells), -1, np.int64)
    cell_item[item_cells] = np.arange(len(item_cells))
    sums = mask_sums(item_values)
    out = np.full((len(item_values), sums.shape[1], len(graph.cells)), _INF, np.int32)
    queue = np.empty(sums.shape[1] * len(graph.cells), np.int64)
    for k in range(len(item_values)):
        _reverse_bfs(
            graph.rev_ptr, graph.rev_src, cell_item, item_cells, sums[k], goal, out[k], queue
        )
    return out


@numba.njit(cache=True)
def _reverse_bfs(rev_ptr, rev_src, cell_item, item_cells, mask_sum, goal, out, queue):
    n = item_cells.shape[0]
    n_masks = 1 << n
    tail = 0
    # Depth 1: one step before a pickup that reaches the goal (the only way into a goal state).
    for i in range(n):
        ci = item_cells[i]
        bit = 1 << i
        for m in range(n_masks):
            if m & bit or mask_sum[m] >= goal or mask_sum[m | bit] < goal:
                continue
            for e in range(rev_ptr[ci], rev_ptr[ci + 1]):
                c = rev_src[e]
                j = cell_item[c]
                if j >= 0 and ((m >> j) & 1) == 0:
                    continue
                if out[m, c] == _INF:
                    out[m, c] = 1
                    queue[tail] = m * out.shape[1] + c
                    tail += 1
    head = 0
    n_cells = out.shape[1]
    while head < tail:
        s = queue[head]
        head += 1
        m = s // n_cells
        c2 = s - m * n_cells
        d = out[m, c2] + 1
        i = cell_item[c2]
        for e in range(rev_ptr[c2], rev_ptr[c2 + 1]):
            c = rev_src[e]
            j = cell_item[c]
            for alt in range(2 if i >= 0 else 1):
                pm = m ^ (1 << i) if alt == 1 else m
                if mask_sum[pm] >= goal:
                    continue
                if j >= 0 and ((pm >> j) & 1) == 0:
                    continue
                if out[pm, c] == _INF:
                    out[pm, c] = d
                    queue[tail] = pm * n_cells + c
                    tail += 1


def first_pick_paths(
    graph: Graph, source: int, item_cells: np.ndarray, present: np.ndarray
) -> tuple[np.ndarray, list[list[int]]]:
    """Shortest walks from compact cell ``source`` to each present item that pick nothing else.

    Returns (N,) lengths (-1: no such walk, or item absent) and each walk's actions.
    """
    n = len(item_cells)
    blocking = np.full(len(graph.cells), -1, np.int64)
    blocking[item_cells[present]] = np.flatnonzero(present)
    parent = np.full(len(graph.cells), -1, np.int64)
    parent_action = np.full(len(graph.cells), -1, np.int64)
    dist = np.full(len(graph.cells), -1, np.int64)
    dist[source] = 0
    todo = deque([source])
    while todo:
        c = todo.popleft()
        if blocking[c] >= 0 and c != source:
            continue  # entering a present item picks it up: the walk ends there
        for a in range(4):
            c2 = int(graph.move[c, a])
            if dist[c2] < 0:
                dist[c2] = dist[c] + 1
                parent[c2], parent_action[c2] = c, a
                todo.append(c2)
    lengths = np.full(n, -1, np.int64)
    paths: list[list[int]] = [[] for _ in range(n)]
    for i in np.flatnonzero(present):
        c = int(item_cells[i])
        if dist[c] <= 0:
            continue
        lengths[i] = dist[c]
        walk = []
        while c != source:
            walk.append(int(parent_action[c]))
            c = int(parent[c])
        paths[i] = walk[::-1]
    return lengths, paths


# ----------------------------------------------------------------------------------------------
# The policy


def _cell(rc: np.ndarray, cols: int) -> int:
    rc = np.asarray(rc).reshape(-1)
    return int(rc[0]) * cols + int(rc[1])


class BeliefPlanner:
    """Plans over sampled value scenarios drawn from history-fitted beliefs; recalls when it pays.

    ``scenarios`` is the number of value scenarios drawn at each reveal; ``seed`` with the map
    seed fixes their draws, so an episode replays exactly. See the module docstring.
    """

    name = "belief"
    privileged = False

    def __init__(self, layout: Layout, scenarios: int = 32, seed: int = 0) -> None:
        self.layout = layout
        self.scenarios = int(scenarios)
        self.seed = int(seed)
        self.graph = Graph.of(layout)
        self._subgoal = SUBGOAL_NONE
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        self._predictions: list[Prediction] = []
        self._known_key: bytes | None = None
        self._present_key: bytes | None = None
        self._cost: np.ndarray | None = None  # (K, 2^N, C)
        self._sums: np.ndarray | None = None  # (K, 2^N)
        self._plan: list[tuple[int, int]] = []  # (action, subgoal) still to take
        self._expected: int | None = None
        self._start_paths: tuple[np.ndarray, list[list[int]]] | None = None

    # The protocol -----------------------------------------------------------------------------

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        episode_seed = observation_seed(observation)  # no map identity needed
        self._rng = np.random.Generator(
            np.random.PCG64(np.random.SeedSequence([self.seed, episode_seed]))
        )
        history = np.asarray(observation["history"], np.float64)
        self._predictions = [predict(history[t]) for t in range(NUM_TYPES)]
        self._known_key = self._present_key = None
        self._cost = self._sums = None
        self._plan, self._expected = [], None
        self._start_paths = None
        self._subgoal = SUBGOAL_NONE

    def act(self, observation: dict[str, np.ndarray]) -> int:
        if not self._predictions:
            self.reset(observation, None)
        cols = self.layout.board.cols
        pos = self.graph.index[_cell(observation["position"], cols)]
        known = np.asarray(observation["known_types"], bool)
        present = np.asarray(observation["items_present"], bool)
        if known.tobytes() != self._known_key:
            self._draw_scenarios(observation, known)
        if present.tobytes() != self._present_key or pos != self._expected or not self._plan:
            self._present_key = present.tobytes()
            self._choose(observation, int(pos), present)
        if not self._plan:
            self._subgoal = SUBGOAL_NONE
            return 0
        a, self._subgoal = self._plan.pop(0)
        start = self.graph.index[_cell(observation["start"], cols)]
        self._expected = int(start) if a == _RECALL else int(self.graph.move[pos, a])
        return a

    def subgoal(self) -> int:
        """The item it is heading for, or ``SUBGOAL_RECALL`` while recalling."""
        return self._subgoal

    # The batched protocol: a planner per map of a lockstep run, each as map-by-map play has it.

    def reset_batch(self, observations: dict[str, np.ndarray], info: Any = None) -> None:
        self._rows = PerRow(lambda: BeliefPlanner(self.layout, self.scenarios, self.seed))
        self._rows.reset_batch(observations, info)

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        return self._rows.act_batch(observations)

    def subgoal_batch(self) -> np.ndarray:
        return self._rows.subgoal_batch()

    # Planning ---------------------------------------------------------------------------------

    def _draw_scenarios(self, observation: dict[str, np.ndarray], known: np.ndarray) -> None:
        self._known_key = known.tobytes()
        item_types = np.asarray(observation["item_types"], np.int64)
        values = sample_scenarios(
            self.layout,
            self._predictions,
            known,
            np.asarray(observation["known_values"], np.float64),
            item_types,
            self._rng,
            self.scenarios,
        )
        item_values = values[:, item_types]
        cells = self._item_cells(observation)
        self._cost = cost_to_go(self.graph, cells, item_values, self.layout.goal_score)
        self._sums = mask_sums(item_values)

    def _item_cells(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        rc = np.asarray(observation["item_positions"], np.int64)
        return self.graph.index[rc[:, 0] * self.layout.board.cols + rc[:, 1]]

    def _choose(self, observation: dict[str, np.ndarray], pos: int, present: np.ndarray) -> None:
        """Set the plan: the walk to the next item (after a recall if that is better)."""
        assert self._cost is not None and self._sums is not None
        cols = self.layout.board.cols
        start = int(self.graph.index[_cell(observation["start"], cols)])
        cells = self._item_cells(observation)
        n = len(cells)
        mask0 = int(sum(1 << int(i) for i in np.flatnonzero(~present)))
        steps_left = self.layout.horizon - int(np.asarray(observation["steps"]).reshape(-1)[0])
        goal = self.layout.goal_score
        via_recall = self._cost[:, 0, start].astype(np.int64) + 1  # (K,)
        if self._start_paths is None:
            self._start_paths = first_pick_paths(self.graph, start, cells, np.ones(n, bool))
        options: list[
            tuple[float, int, int, int, list[int]]
        ] = []  # (cost, recall, length, item, walk)
        here = first_pick_paths(self.graph, pos, cells, present)
        recall_useful = pos != start or mask0 != 0
        for recall in (0, 1):
            if recall and not recall_useful:
                continue
            lengths, walks = self._start_paths if recall else here
            for i in range(n):
                if lengths[i] < 0:
                    continue
                mask = (1 << i) if recall else mask0 | (1 << i)
                length = int(lengths[i]) + recall
                after = np.minimum(self._cost[:, mask, cells[i]].astype(np.int64), via_recall)
                after = np.where(self._sums[:, mask] >= goal, 0, after)
                total = length + after
                total = np.where(total <= steps_left, total, steps_left + self.layout.horizon)
                options.append((float(total.mean()), recall, length, i, walks[i]))
        if not options:
            self._plan = []
            return
        _, recall, _, item, walk = min(options, key=lambda o: (round(o[0], 9), o[1], o[2], o[3]))
        self._plan = ([(_RECALL, SUBGOAL_RECALL)] if recall else []) + [(a, item) for a in walk]
