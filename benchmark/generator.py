"""The map generator: one layout and one seed give one map (start, items, histories, values)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.constants import NUM_TYPES
from benchmark.layouts import Layout
from benchmark.values import PROCESSES, quantise, sample_sequence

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
