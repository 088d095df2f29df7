"""A belief planner: value predictions from the histories, hindsight optimisation over scenarios.

Beliefs. Each unknown type's history is fitted by maximum likelihood under each of the four value
processes of :mod:`benchmark.values`; the fits are weighted by BIC and their one-step-ahead
predictions mixed (:func:`predict`). A revealed type's value is exact.

Acting. At a decision point (the start, and after each pickup or recall) the planner draws ``K``
scenarios of the current values from the beliefs, conditioned on what the generator guarantees
(:func:`sample_scenarios`), and computes, for each scenario, the exact number of steps to the goal
from every state (cell, items collected), recall included (:func:`cost_to_go`, the same search
as :func:`benchmark.solver.solve`, run backwards from the goal). It then picks the next item to
go for, directly or after a recall, that minimises the mean over scenarios of (steps to that item
+ steps to the goal after its pickup), and walks to it. Only the path up to the next pickup is
costed honestly; after it, each scenario is solved in hindsight. That is what makes going to an
arm and recalling after a low reveal look right on the unbalanced cross, where a plain per-step
hindsight planner, which believes it already knows the jackpot, would wait at the start.

The planner reads nothing but the observation, the public layout and ``info["map_seed"]`` (to
seed its scenario sampling), so it can be scored like any submission.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from benchmark.constants import NUM_TYPES, SUBGOAL_NONE, SUBGOAL_RECALL
from benchmark.layouts import Layout
from benchmark.values import quantise

_RECALL = 4
_INF = 1 << 30
_LOG_2PI = math.log(2 * math.pi)
# Lower bounds on fitted spreads: a 10-value history can make an unbounded MLE degenerate.
_MIN_SIGMA = 0.05  # normal processes, in value units
_MIN_LOG_SIGMA = 0.005  # log-return processes
_MAX_JUMPS = 3  # Merton: the mixture over jump counts is truncated here


# ----------------------------------------------------------------------------------------------
# Beliefs


@dataclass(frozen=True)
class ProcessFit:
    """One process fitted to one history: its MLE parameters and maximised log-likelihood.

    ``loglik`` is the density of the whole history in value units (log-return models include
    the Jacobian), so fits of different processes compare; ``n_params`` counts the level too.
    """

    process: str
    params: dict[str, float]
    loglik: float
    n_params: int
    last: float  # the newest history value, the anchor of the Markov processes

    def bic(self, n: int) -> float:
        """The Bayesian information criterion over ``n`` observations."""
        return self.n_params * math.log(n) - 2.0 * self.loglik

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size,) draws of the next value under this fit (unquantised)."""
        p = self.params
        eps = rng.standard_normal(size)
        if self.process == "pure_normal":
            return p["mean"] + p["predictive_sigma"] * eps
        if self.process == "progressive_normal":
            return self.last + p["sigma"] * eps
        if self.process == "gbm":
            return self.last * np.exp(p["drift"] + p["predictive_sigma"] * eps)
        n = np.minimum(rng.poisson(p["lambda"], size), _MAX_JUMPS)
        jumps = n * p["jump_mu"] + np.sqrt(n) * p["jump_sigma"] * rng.standard_normal(size)
        return self.last * np.exp(p["drift"] + p["sigma"] * eps + jumps)


@dataclass(frozen=True)
class Prediction:
    """The predictive distribution of a type's current value: a BIC-weighted mixture of fits."""

    fits: tuple[ProcessFit, ...]
    weights: np.ndarray  # (len(fits),) sums to 1

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size,) draws of the current value (unquantised)."""
        which = rng.choice(len(self.fits), size=size, p=self.weights)
        out = np.empty(size)
        for j, fit in enumerate(self.fits):
            sel = which == j
            if sel.any():
                out[sel] = fit.sample(rng, int(sel.sum()))
        return out

    def weight_of(self, process: str) -> float:
        """The mixture weight of ``process`` (0 if it could not be fitted)."""
        return float(
            sum(w for f, w in zip(self.fits, self.weights, strict=True) if f.process == process)
        )


def _normal_loglik(
    r: np.ndarray | float, mu: np.ndarray | float, sigma: np.ndarray | float
) -> np.ndarray:
    z = (r - mu) / sigma
    return -0.5 * (z * z + _LOG_2PI) - np.log(sigma)


def fit_pure_normal(x: np.ndarray) -> ProcessFit:
    """i.i.d. ``N(mean, sigma)``: sample mean and (MLE) standard deviation."""
    n = len(x)
    mean = float(x.mean())
    sigma = max(float(x.std()), _MIN_SIGMA)
    ll = float(_normal_loglik(x, mean, sigma).sum())
    # The predictive spread adds the uncertainty of the mean and undoes the MLE's bias.
    pred = sigma * math.sqrt((n + 1) / max(n - 1, 1))
    params = {"mean": mean, "sigma": sigma, "predictive_sigma": pred}
    return ProcessFit("pure_normal", params, ll, 2, float(x[-1]))


def fit_progressive_normal(x: np.ndarray) -> ProcessFit:
    """Random walk ``x_k ~ N(x_{k-1}, sigma)``; the level is fitted too (it equals ``x_0``)."""
    d = np.diff(x)
    sigma = max(math.sqrt(float((d * d).sum()) / len(x)), _MIN_SIGMA)
    ll = float(_normal_loglik(d, 0.0, sigma).sum() + _normal_loglik(0.0, 0.0, sigma))
    return ProcessFit("progressive_normal", {"sigma": sigma}, ll, 2, float(x[-1]))


def _log_returns(x: np.ndarray) -> np.ndarray | None:
    return np.diff(np.log(x)) if len(x) >= 3 and np.all(x > 0) else None


def fit_gbm(x: np.ndarray) -> ProcessFit | None:
    """Geometric Brownian motion: mean and spread of the log-returns; None unless all ``x > 0``.

    ``drift`` is the log-return mean ``mu - sigma^2 / 2``; ``mu`` is reported for comparison.
    """
    r = _log_returns(x)
    if r is None:
        return None
    drift = float(r.mean())
    sigma = max(float(r.std()), _MIN_LOG_SIGMA)
    jacobian = float(np.log(x).sum())
    ll = float(_normal_loglik(r, drift, sigma).sum() + _normal_loglik(0.0, 0.0, sigma)) - jacobian
    m = len(r)
    params = {
        "mu": drift + 0.5 * sigma**2,
        "sigma": sigma,
        "drift": drift,
        "predictive_sigma": sigma * math.sqrt((m + 1) / max(m - 1, 1)),
    }
    return ProcessFit("gbm", params, ll, 3, float(x[-1]))


def _merton_loglik(r: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(P,) log-likelihoods of the returns ``r`` (R,) under each parameter row of ``theta``.

    ``theta`` (P, 5): drift, sigma, lambda, jump_mu, jump_sigma; jump counts 0..3, renormalised.
    """
    drift, sigma, lam, jmu, jsig = (theta[:, j, None, None] for j in range(5))
    n = np.arange(_MAX_JUMPS + 1)[None, None, :]
    log_pn = n * np.log(lam) - lam - np.array([math.lgamma(k + 1) for k in range(_MAX_JUMPS + 1)])
    log_pn = log_pn - np.logaddexp.reduce(log_pn, axis=-1, keepdims=True)
    sd = np.sqrt(sigma**2 + n * jsig**2)
    comp = log_pn + _normal_loglik(r[None, :, None], drift + n * jmu, sd)  # (P, R, J)
    return np.logaddexp.reduce(comp, axis=-1).sum(axis=-1)


def fit_merton(x: np.ndarray, sweeps: int = 4) -> ProcessFit | None:
    """Merton jump diffusion, approximate MLE; None unless all ``x > 0``.

    The likelihood of each log-return is a Poisson mixture over 0..3 jumps; it is maximised by
    coordinate ascent over bounded grids, starting from the GBM fit.
    """
    r = _log_returns(x)
    if r is None:
        return None
    sigma0 = max(float(r.std()), _MIN_LOG_SIGMA)
    grids = (
        float(np.median(r)) + sigma0 * np.linspace(-1.0, 1.0, 21),  # drift
        np.geomspace(_MIN_LOG_SIGMA * 4, max(2 * sigma0, 0.05), 21),  # sigma
        np.geomspace(0.01, 2.0, 17),  # lambda
        np.linspace(-0.5, 0.5, 21),  # jump_mu
        np.geomspace(0.02, 1.0, 17),  # jump_sigma
    )
    theta = np.array([float(r.mean()), sigma0, 0.1, 0.0, 0.2])
    best = float(_merton_loglik(r, theta[None])[0])
    for _ in range(sweeps):
        for j, grid in enumerate(grids):
            cand = np.repeat(theta[None], len(grid), axis=0)
            cand[:, j] = grid
            ll = _merton_loglik(r, cand)
            k = int(np.argmax(ll))
            if ll[k] > best:
                best, theta = float(ll[k]), cand[k]
    # The first return is free (the level is fitted): it sits at the mixture's mode, near drift.
    first = float(_merton_loglik(np.array([theta[0]]), theta[None])[0])
    ll_total = best + first - float(np.log(x).sum())
    drift, sigma, lam, jmu, jsig = (float(v) for v in theta)
    params = {
        "mu": drift + 0.5 * sigma**2,
        "sigma": sigma,
        "lambda": lam,
        "jump_mu": jmu,
        "jump_sigma": jsig,
        "drift": drift,
    }
    return ProcessFit("merton", params, ll_total, 6, float(x[-1]))


def fit_processes(x: np.ndarray) -> tuple[ProcessFit, ...]:
    """The fits of every process that can explain the history ``x`` (oldest first)."""
    x = np.asarray(x, np.float64)
    fits = [fit_pure_normal(x), fit_progressive_normal(x), fit_gbm(x), fit_merton(x)]
    return tuple(f for f in fits if f is not None)


def predict(x: np.ndarray) -> Prediction:
    """The predictive distribution of the value that follows the history ``x`` (oldest first)."""
    fits = fit_processes(x)
    bic = np.array([f.bic(len(x)) for f in fits])
    w = np.exp(-0.5 * (bic - bic.min()))
    return Prediction(fits, w / w.sum())


# ----------------------------------------------------------------------------------------------
# Scenarios


def sample_scenarios(
    layout: Layout,
    predictions: list[Prediction],
    known: np.ndarray,
    known_values: np.ndarray,
    item_types: np.ndarray,
    rng: np.random.Generator,
    k: int,
) -> np.ndarray:
    """(k', NUM_TYPES) scenarios of the current values; k' = 1 when no present type is unknown.

    Revealed values stay fixed; unknown ones are drawn from their predictions and kept only if
    the map could have been generated with them: the items sum to at least the goal, and for the
    ``unbalanced`` scheme one present type (the jackpot, uniform over the unknown ones: a
    revealed jackpot would have ended the episode) is worth ``U(jackpot)`` while the others sum
    below the goal. If too few draws pass, the rest are taken unconditioned.
    """
    base = np.where(known, known_values, 0.0).astype(np.float64)
    present = np.unique(item_types)
    unknown = present[~known[present]]
    if len(unknown) == 0:
        return base[None]
    goal = layout.goal_score
    counts = np.bincount(item_types, minlength=NUM_TYPES).astype(np.float64)
    unbalanced = layout.value_scheme == "unbalanced"
    if unbalanced:
        # The jackpot is uniform over the unknown present types: stratify it, so that the
        # scenarios weigh every candidate exactly alike and equal options tie exactly.
        k = max(len(unknown), k - k % len(unknown))
    accepted: list[np.ndarray] = []
    n_ok = 0
    last = base[None]
    for _ in range(16):
        batch = 4 * k
        rows = np.arange(batch)
        vals = np.repeat(base[None], batch, axis=0)
        for t in unknown:
            vals[:, t] = predictions[t].sample(rng, batch)
        ok = np.ones(batch, bool)
        if unbalanced:
            jackpot = unknown[rows % len(unknown)]
            vals[rows, jackpot] = rng.uniform(*layout.jackpot, size=batch)
            vals = quantise(vals)
            per_type = vals * counts
            others = per_type.sum(axis=1) - per_type[rows, jackpot]
            ok &= (vals[rows, jackpot] >= goal) & (others < goal)
        else:
            vals = quantise(vals)
        ok &= (vals * counts).sum(axis=1) >= goal
        accepted.append(vals[ok])
        n_ok += int(ok.sum())
        last = vals
        if n_ok >= k:
            break
    out = np.concatenate(accepted)[:k]
    if len(out) < k:
        out = np.concatenate([out, last[: k - len(out)]])
    return out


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
        map_seed = int((info or {}).get("map_seed", (info or {}).get("episode", 0)))
        self._rng = np.random.Generator(
            np.random.PCG64(np.random.SeedSequence([self.seed, map_seed]))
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
