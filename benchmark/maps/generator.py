"""The map generator: one layout and one seed give one map (start, items, histories, values)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.constants import NUM_TYPES
from benchmark.maps.layouts import Layout
from benchmark.maps.values import PROCESSES, process_values, quantise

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

    The stream, in order: the start cell (random starts), the item cells (random positions), then
    per attempt the types' processes and levels, each type's ``H + 1`` standard normals (for a
    merton type followed by its ``H + 1`` Poisson jump counts and ``H + 1`` normals of the jump
    sizes), and for unbalanced layouts the jackpot type and its value. Layouts with fixed item
    values draw them from their own stream of seed ``FIXED_VALUE_SEED``.
    """
    return generate_maps(layout, [seed])[0]


def generate_maps(layout: Layout, seeds: Sequence[int] | np.ndarray) -> list[Map]:
    """``[generate_map(layout, s) for s in seeds]``: every seed draws from its own stream, and
    the value processes and feasibility tests run on all maps at once, one round of resampling
    at a time."""
    return draw_maps(layout, seeds).maps()


@dataclass(frozen=True, eq=False)
class MapBatch:
    """Maps of one layout as arrays, row ``i`` holding map ``i``'s fields (as :meth:`maps`
    gives them): what a batched state is reset from without a ``Map`` object per map."""

    layout: Layout
    seeds: np.ndarray  # (n,) int64, or object holding Python ints for seeds from 2**63
    start_cells: np.ndarray  # (n,) int64
    item_cells: np.ndarray  # (n, num_items) int64, read-only
    processes: np.ndarray  # (n, NUM_TYPES) int64: index into values.PROCESSES
    levels: np.ndarray  # (n, NUM_TYPES) float64
    sequences: np.ndarray  # (n, NUM_TYPES, history_length + 1): history, then the current value
    attempts: np.ndarray  # (n,) int64

    def __len__(self) -> int:
        return len(self.start_cells)

    @property
    def history(self) -> np.ndarray:
        """(n, NUM_TYPES, history_length) the visible past values, oldest first."""
        return self.sequences[:, :, : self.layout.history_length]

    @property
    def values(self) -> np.ndarray:
        """(n, NUM_TYPES) the hidden current values."""
        return self.sequences[:, :, self.layout.history_length]

    def maps(self) -> list[Map]:
        """One ``Map`` per row."""
        layout, h = self.layout, self.layout.history_length
        values = self.values.copy()
        values.setflags(write=False)
        cells = (
            [layout.board.item_cells] * len(self)
            if not layout.random_item_positions
            else list(self.item_cells)
        )
        return [
            Map(
                layout=layout.key,
                layout_version=layout.version,
                seed=seed,
                start_cell=start,
                item_cells=cells_,
                item_types=layout.board.item_types,
                processes=procs_,
                levels=levels_,
                history=seqs_[:, :h],
                values=values_,
                attempts=tries,
            )
            for seed, start, cells_, procs_, levels_, seqs_, values_, tries in zip(
                self.seeds.tolist(),
                self.start_cells.tolist(),
                cells,
                self.processes,
                self.levels,
                self.sequences,
                values,
                self.attempts.tolist(),
                strict=True,
            )
        ]


def draw_maps(layout: Layout, seeds: Sequence[int] | np.ndarray) -> MapBatch:
    """The maps of ``seeds`` as one :class:`MapBatch` (see :func:`generate_map` for the
    stream). The streams are numpy's ``PCG64(seed)``, drawn by compiled code that gives numpy's
    ``Generator`` draws to the bit (:mod:`.stream_kernels`), in one call for all maps."""
    from benchmark.maps import stream_kernels as kernels

    seeds = _check_seeds(seeds)
    board, n_maps = layout.board, len(seeds)
    streams = _streams(seeds)
    if layout.random_item_positions:
        starts, item_cells = _draw_positions(layout, seeds, streams)
    else:
        if layout.random_start:
            starts = np.empty(n_maps, np.int64)
            kernels.draw_starts(streams, board.free_cells.astype(np.int64), starts)  # rng.choice
        else:
            starts = np.full(n_maps, board.start_cell, np.int64)
        item_cells = np.broadcast_to(board.item_cells, (n_maps, board.num_items))
    if not layout.random_item_values:
        streams = np.tile(_streams(np.array([FIXED_VALUE_SEED])), (n_maps, 1))
    procs, levels, seqs, attempts = _draw_values(layout, streams, seeds)
    global_procs = layout.value_processes.ids[procs]
    for arr in (seqs, levels):
        arr.setflags(write=False)  # and so every map's views of them
    return MapBatch(layout, seeds, starts, item_cells, global_procs, levels, seqs, attempts)


def _check_seeds(seeds: Sequence[int] | np.ndarray) -> np.ndarray:
    """The seeds as an int64 array, or an object array of Python ints if one is 2**63 or more."""
    if isinstance(seeds, np.ndarray) and seeds.dtype == np.int64 and seeds.ndim == 1:
        if len(seeds) and seeds.min() < 0:
            _check_seed(int(seeds.min()))
        return seeds.copy()
    checked = [_check_seed(s) for s in seeds]
    if checked and max(checked) >= 2**63:
        return np.array(checked, object)
    return np.array(checked, np.int64)


def _streams(seeds: np.ndarray) -> np.ndarray:
    """(n, 6) uint64: each seed's ``PCG64(seed)`` as :mod:`.stream_kernels` steps it."""
    from benchmark.maps import stream_kernels as kernels

    streams = np.zeros((len(seeds), 6), np.uint64)
    if seeds.dtype == np.int64:
        kernels.seed_streams(seeds, streams)
        return streams
    for i, seed in enumerate(seeds.tolist()):
        streams[i] = _stream_of(np.random.PCG64(seed))
    return streams


def _stream_of(bit_generator: np.random.PCG64) -> list[int]:
    state = bit_generator.state
    s, inc = state["state"]["state"], state["state"]["inc"]
    mask = 2**64 - 1
    return [s >> 64, s & mask, inc >> 64, inc & mask, state["has_uint32"], state["uinteger"]]


def _draw_positions(
    layout: Layout, seeds: np.ndarray, streams: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Random start (if the layout has one) and item cells, drawn by numpy's ``Generator`` on
    each stream, which then goes on from where they left it."""
    board = layout.board
    free = board.free_cells
    cells = np.union1d(board.free_cells, board.item_cells)
    starts = np.full(len(seeds), board.start_cell, np.int64)
    item_cells = np.empty((len(seeds), board.num_items), np.int64)
    for i, seed in enumerate(seeds.tolist()):
        bit_generator = np.random.PCG64(seed)
        r = np.random.Generator(bit_generator)
        if layout.random_start:
            starts[i] = int(free[r.integers(0, len(free))])  # what rng.choice(free) draws
        picked = r.choice(cells[cells != starts[i]], size=board.num_items, replace=False)
        item_cells[i] = np.sort(picked)
        streams[i] = _stream_of(bit_generator)
    item_cells.setflags(write=False)
    return starts, item_cells


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer):
        raise TypeError(f"map seed must be an integer, got {seed!r} ({type(seed).__name__})")
    if seed < 0:
        raise ValueError(f"map seed must be >= 0, got {seed}")
    return int(seed)


def _draw_values(
    layout: Layout, streams: np.ndarray, seeds: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each map's feasible value draws from its stream ``streams[i]``: (maps, T) process indices
    into ``layout.processes``, (maps, T) levels, (maps, T, H + 1) sequences with the current
    values (the jackpot's included) last, and (maps,) attempts."""
    from benchmark.maps import stream_kernels as kernels

    processes = layout.value_processes
    n_types, length = NUM_TYPES, layout.history_length + 1
    merton, rate = processes.merton, processes.jump_rate
    unbalanced = layout.value_scheme == "unbalanced"
    types, goal = layout.board.item_types, layout.goal_score
    present = np.unique(types) if unbalanced else types
    counts = np.bincount(types, minlength=n_types).astype(np.float64)  # items of each type
    tables = kernels.ziggurat_tables()
    level, jackpot_range = np.array(layout.level, np.float64), np.array(layout.jackpot, np.float64)
    n_maps = len(streams)
    pending = np.arange(n_maps)  # the maps still to draw for, in order
    for attempt in range(1, MAX_ATTEMPTS + 1):
        k = len(pending)
        procs = np.empty((k, n_types), np.int64)
        uniforms = np.empty((k, n_types))
        eps = np.empty((k, n_types, length))
        n_jumps = np.zeros((k, n_types, length), np.int64)
        z = np.zeros((k, n_types, length))
        jackpot = np.zeros(k, np.int64)
        jackpot_u = np.zeros(k)
        kernels.draw_values(
            streams, pending, len(processes.names), level, merton, rate, math.exp(-rate),
            present if unbalanced else np.zeros(0, np.int64), jackpot_range, tables,
            procs, uniforms, eps, n_jumps, z, jackpot, jackpot_u,
        )  # fmt: skip
        levels = quantise(uniforms)
        rows = k * n_types
        jumps = (n_jumps.reshape(rows, length), z.reshape(rows, length)) if merton >= 0 else ()
        seqs = process_values(
            processes, procs.reshape(rows), levels.reshape(rows), eps.reshape(rows, length), *jumps
        ).reshape(k, n_types, length)
        values = seqs[:, :, -1]  # a view: the jackpot's value is written into seqs
        # Values are multiples of 1/VALUE_QUANTUM, so these sums are exact in any order.
        if unbalanced:
            at_k = np.arange(k)
            values[at_k, jackpot] = quantise(jackpot_u)
            total = values @ counts
            best = values[at_k, jackpot]
            others = total - counts[jackpot] * best  # the items of all other types
            feasible = (best >= goal) & (goal > others) & (total >= goal)
        else:
            feasible = values @ counts >= goal
        if attempt == 1:  # every map drew, in order: its rows stand until redrawn
            procs_out, levels_out, seqs_out = procs, levels, seqs
            attempts = np.ones(n_maps, np.int64)
        else:
            done = pending[feasible]
            procs_out[done], levels_out[done], seqs_out[done] = (
                procs[feasible],
                levels[feasible],
                seqs[feasible],
            )
            attempts[done] = attempt
        pending = pending[~feasible]
        if not len(pending):
            return procs_out, levels_out, seqs_out, attempts
    raise RuntimeError(
        f"{layout.source}: no feasible values in {MAX_ATTEMPTS} draws for seed "
        f"{seeds[int(pending[0])]}; raise 'level' or lower 'goal_score'"
    )
