"""The map generator: one layout and one seed give one map (start, items, histories, values)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.constants import NUM_TYPES
from benchmark.layouts import Layout
from benchmark.values import PROCESSES, process_values, quantise, sample_sequence

MAX_ATTEMPTS = 10_000
FIXED_VALUE_SEED = 0  # the value stream of layouts with random_item_values: false


@dataclass(frozen=True, eq=False)
class Map:
    """Everything one episode's world is. ``values`` is hidden from the agent."""

    layout: str  # layout name
    layout_version: int
    seed: int
    start_cell: int
    item_cells: np.ndarray  # (num_items,) int64: flat cells
    item_types: np.ndarray  # (num_items,) int64
    processes: np.ndarray  # (NUM_TYPES,) int64: index into values.PROCESSES
    levels: np.ndarray  # (NUM_TYPES,) float64
    history: np.ndarray  # (NUM_TYPES, history_length) float64, oldest first
    values: np.ndarray  # (NUM_TYPES,) float64: hidden current values
    attempts: int  # value draws rejected before this one, plus one

    def item_values(self) -> np.ndarray:
        """(num_items,) the current value of each item."""
        return self.values[self.item_types]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; floats round-trip exactly."""
        return {
            "layout": self.layout,
            "layout_version": self.layout_version,
            "seed": self.seed,
            "start_cell": self.start_cell,
            "item_cells": self.item_cells.tolist(),
            "item_types": self.item_types.tolist(),
            "processes": [PROCESSES[p] for p in self.processes],
            "levels": self.levels.tolist(),
            "history": self.history.tolist(),
            "values": self.values.tolist(),
            "attempts": self.attempts,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Map:
        return cls(
            layout=d["layout"],
            layout_version=int(d["layout_version"]),
            seed=int(d["seed"]),
            start_cell=int(d["start_cell"]),
            item_cells=np.asarray(d["item_cells"], dtype=np.int64),
            item_types=np.asarray(d["item_types"], dtype=np.int64),
            processes=np.asarray([PROCESSES.index(p) for p in d["processes"]], dtype=np.int64),
            levels=np.asarray(d["levels"], dtype=np.float64),
            history=np.asarray(d["history"], dtype=np.float64),
            values=np.asarray(d["values"], dtype=np.float64),
            attempts=int(d["attempts"]),
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Map) and self.to_dict() == other.to_dict()


def generate_map(layout: Layout, seed: int) -> Map:
    """The map of ``seed``: a PCG64 stream drawn in a fixed order, resampled until feasible.

    Feasible means the items on the board sum to at least the goal score, so that collecting
    everything, as the greedy expert does, succeeds. For ``unbalanced`` layouts, moreover, one
    present type drawn at random (the jackpot) is worth ``U(jackpot) >= goal`` while the items of
    all other types together stay below the goal; the histories are drawn as usual, so they do
    not tell which type is the jackpot.
    """
    if seed < 0:
        raise ValueError(f"map seed must be >= 0, got {seed}")
    rng = np.random.Generator(np.random.PCG64(seed))
    board = layout.board
    start = int(rng.choice(board.free_cells)) if layout.random_start else board.start_cell
    item_cells = board.item_cells
    if layout.random_item_positions:
        candidates = np.setdiff1d(np.union1d(board.free_cells, board.item_cells), [start])
        item_cells = np.sort(rng.choice(candidates, size=board.num_items, replace=False))
    item_types = board.item_types
    value_rng = (
        rng if layout.random_item_values else np.random.Generator(np.random.PCG64(FIXED_VALUE_SEED))
    )
    h = layout.history_length
    present = np.unique(item_types)
    for attempt in range(1, MAX_ATTEMPTS + 1):  # noqa: B007 (kept as the attempts count)
        procs = value_rng.integers(len(layout.processes), size=NUM_TYPES)
        levels = quantise(value_rng.uniform(*layout.level, size=NUM_TYPES))
        seqs = np.stack(
            [
                sample_sequence(
                    value_rng,
                    layout.processes[p],
                    float(levels[t]),
                    layout.process_params(layout.processes[p]),
                    h + 1,
                )
                for t, p in enumerate(procs)
            ]
        )
        history, values = seqs[:, :h], seqs[:, h].copy()
        if layout.value_scheme == "unbalanced":
            jackpot = int(value_rng.choice(present))
            values[jackpot] = quantise(value_rng.uniform(*layout.jackpot))
            others = values[item_types[item_types != jackpot]].sum()
            feasible = values[jackpot] >= layout.goal_score > others
        else:
            feasible = True
        feasible = feasible and values[item_types].sum() >= layout.goal_score
        if feasible:
            break
    else:
        raise RuntimeError(
            f"{layout.source}: no feasible values in {MAX_ATTEMPTS} draws for seed {seed}; "
            "raise 'level' or lower 'goal_score'"
        )
    global_procs = np.array([PROCESSES.index(layout.processes[p]) for p in procs], dtype=np.int64)
    for arr in (item_cells, history, values, levels):
        arr.setflags(write=False)
    return Map(
        layout=layout.name,
        layout_version=layout.version,
        seed=int(seed),
        start_cell=start,
        item_cells=np.asarray(item_cells, dtype=np.int64),
        item_types=item_types,
        processes=global_procs,
        levels=levels,
        history=history,
        values=values,
        attempts=attempt,
    )


def generate_maps(layout: Layout, seeds: Sequence[int] | np.ndarray) -> list[Map]:
    """``[generate_map(layout, s) for s in seeds]``, the same maps to the bit, batched.

    Each seed still draws from its own PCG64 stream in :func:`generate_map`'s
    order (consecutive normal draws merged into one call, which numpy fills alike); the value
    processes, clipping, quantisation and feasibility tests then run on all maps at once, one
    round of resampling at a time. Layouts with random item positions or fixed item values take
    the single-map path. Both compute values with :func:`benchmark.values.process_values`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    if layout.random_item_positions or not layout.random_item_values or min(seeds, default=0) < 0:
        return [generate_map(layout, s) for s in seeds]
    board, names = layout.board, layout.processes
    n_maps, n_types, h = len(seeds), NUM_TYPES, layout.history_length
    length = h + 1
    merton = names.index("merton") if "merton" in names else -1
    lam = layout.process_params("merton")["lambda"] if merton >= 0 else 0.0
    rngs = [np.random.Generator(np.random.PCG64(s)) for s in seeds]
    if layout.random_start:
        free = board.free_cells  # rng.choice(free) draws integers(0, len(free)), as here
        starts = [int(free[r.integers(0, len(free))]) for r in rngs]
    else:
        starts = [board.start_cell] * n_maps
    unbalanced = layout.value_scheme == "unbalanced"
    types, goal = board.item_types, layout.goal_score
    present = np.unique(types)
    level_lo, level_hi = layout.level
    procs_out = np.empty((n_maps, n_types), np.int64)
    levels_out = np.empty((n_maps, n_types))
    seqs_out = np.empty((n_maps, n_types, length))
    attempts = np.zeros(n_maps, np.int64)
    pending = np.arange(n_maps)
    for attempt in range(1, MAX_ATTEMPTS + 1):
        k = len(pending)
        procs = np.empty((k, n_types), np.int64)
        uniforms = np.empty((k, n_types))
        normals = np.zeros((k, 2 * n_types * length))  # eps_t, then z_t for a merton type t
        n_jumps = np.zeros((k, n_types, length), np.int64)
        jackpot = np.zeros(k, np.int64)
        jackpot_u = np.zeros(k)
        for r, b in enumerate(pending.tolist()):
            rng = rngs[b]
            p = rng.integers(len(names), size=n_types)
            procs[r] = p
            uniforms[r] = rng.uniform(level_lo, level_hi, size=n_types)
            row = normals[r]
            p_list = p.tolist()
            if merton not in p_list:
                rng.standard_normal(out=row[: n_types * length])
            else:
                at = due = 0  # normals drawn so far, normals due before the next Poisson draw
                for t, pt in enumerate(p_list):
                    due += length
                    if pt == merton:
                        rng.standard_normal(out=row[at : at + due])
                        at, due = at + due, length
                        n_jumps[r, t] = rng.poisson(lam, length)
                rng.standard_normal(out=row[at : at + due])
            if unbalanced:
                jackpot[r] = present[rng.integers(0, len(present))]  # rng.choice(present)
                jackpot_u[r] = rng.uniform(*layout.jackpot)
        sizes = length * (1 + (procs == merton))
        first = (np.cumsum(sizes, axis=1) - sizes)[:, :, None] + np.arange(length)
        eps = np.take_along_axis(normals, first.reshape(k, -1), axis=1).reshape(first.shape)
        z = np.take_along_axis(
            normals, np.minimum(first + length, normals.shape[1] - 1).reshape(k, -1), axis=1
        ).reshape(first.shape)
        levels = quantise(uniforms)
        seqs = np.empty((k, n_types, length))
        for j, name in enumerate(names):
            sel = procs == j
            if sel.any():  # a row per (map, type) of this process
                seqs[sel] = process_values(
                    name,
                    levels[sel][:, None],
                    layout.process_params(name),
                    eps[sel],
                    n_jumps[sel],
                    z[sel],
                )
        values = seqs[:, :, h]
        # Values are multiples of 1/VALUE_QUANTUM, so these sums are exact in any order.
        if unbalanced:
            rows = np.arange(k)
            values[rows, jackpot] = quantise(jackpot_u)
            others = np.where(types != jackpot[:, None], values[:, types], 0.0).sum(axis=1)
            feasible = (values[rows, jackpot] >= goal) & (goal > others)
        else:
            feasible = np.ones(k, bool)
        feasible &= values[:, types].sum(axis=1) >= goal
        done = pending[feasible]
        procs_out[done], levels_out[done], seqs_out[done] = (
            procs[feasible],
            levels[feasible],
            seqs[feasible],
        )
        attempts[done] = attempt
        pending = pending[~feasible]
        if not len(pending):
            break
    else:
        raise RuntimeError(
            f"{layout.source}: no feasible values in {MAX_ATTEMPTS} draws for seed "
            f"{seeds[int(pending[0])]}; raise 'level' or lower 'goal_score'"
        )
    global_procs = np.array([PROCESSES.index(p) for p in names], np.int64)[procs_out]
    values_out = seqs_out[:, :, h].copy()
    for arr in (seqs_out, values_out, levels_out):
        arr.setflags(write=False)  # and so every map's views of them, as generate_map's arrays
    name, version = layout.name, layout.version
    maps = [
        Map(
            layout=name,
            layout_version=version,
            seed=seed,
            start_cell=start,
            item_cells=board.item_cells,
            item_types=types,
            processes=procs,
            levels=levels,
            history=seqs[:, :h],
            values=values,
            attempts=tries,
        )
        for seed, start, procs, levels, seqs, values, tries in zip(
            seeds,
            starts,
            global_procs,
            levels_out,
            seqs_out,
            values_out,
            attempts.tolist(),
            strict=True,
        )
    ]
    return maps
