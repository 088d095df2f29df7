"""What the agent sees: the one door out of the state.

Hidden current values stay in ``State.values``; the observation carries a type's value only once
that type is known (``known_values`` is 0 elsewhere). Every other part of the package builds
observations through :func:`observe`.
"""

from __future__ import annotations

import functools
import operator

import numpy as np
from gymnasium import spaces

from benchmark.constants import MAX_ITEMS, NUM_TYPES, VALUE_LIMIT
from benchmark.core.interface import OBS_KEYS, record_dtype
from benchmark.core.rules import State
from benchmark.maps.layouts import Layout


def observation_space(layout: Layout) -> spaces.Dict:
    """The Dict space of one observation of ``layout``."""
    board = layout.board
    n, h = board.num_items, layout.history_length
    rc_high = np.array([board.rows - 1, board.cols - 1], np.int64)
    f64 = np.float64
    v, inv = VALUE_LIMIT, VALUE_LIMIT * MAX_ITEMS
    return spaces.Dict(
        {
            "position": spaces.Box(0, rc_high, (2,), np.int64),  # (row, col)
            "start": spaces.Box(0, rc_high, (2,), np.int64),  # (row, col), where recall leads
            "walls": spaces.MultiBinary((board.rows, board.cols)),  # (rows, cols)
            "item_positions": spaces.Box(0, np.tile(rc_high, (n, 1)), (n, 2), np.int64),  # (N, 2)
            "item_types": spaces.Box(0, NUM_TYPES - 1, (n,), np.int64),  # (N,)
            "items_present": spaces.MultiBinary(n),  # (N,) 1 while on the board
            "known_types": spaces.MultiBinary(NUM_TYPES),  # (T,) 1 once revealed
            "known_values": spaces.Box(-v, v, (NUM_TYPES,), f64),  # (T,) 0 if unknown
            "history": spaces.Box(-v, v, (NUM_TYPES, h), f64),  # (T, H) oldest first
            "inventory": spaces.Box(-inv, inv, (1,), f64),
            "goal": spaces.Box(0, max(layout.goal_score, 0), (1,), f64),
            "steps": spaces.Box(0, layout.horizon, (1,), np.int64),
        }
    )


@functools.cache
def _cell_rc(rows: int, cols: int) -> np.ndarray:
    """(rows * cols, 2) int64: the (row, col) of each cell, read-only."""
    table = np.stack(np.divmod(np.arange(rows * cols, dtype=np.int64), cols), axis=-1)
    table.setflags(write=False)
    return table


def observe(state: State, index: np.ndarray | slice | int | None = None) -> dict[str, np.ndarray]:
    """The observations of the slots ``index`` (all slots if None), as fresh arrays.

    With an integer ``index`` the arrays have no batch dimension (one observation).
    """
    sl = slice(None) if index is None else index
    board = state.layout.board
    rc = _cell_rc(board.rows, board.cols)  # rc.take(cells, axis=0): (*cells.shape, 2), a copy
    pos = state.pos[sl]
    known = state.known[sl]
    single = pos.ndim == 0
    walls = board.walls.astype(np.int8)
    if not single:
        walls = np.broadcast_to(walls, (len(pos), *walls.shape)).copy()
    goal = np.empty((*pos.shape, 1))
    goal[...] = state.layout.goal_score
    return {
        "position": rc.take(pos, axis=0),
        "start": rc.take(state.start[sl], axis=0),
        "walls": walls,
        "item_positions": rc.take(state.item_cells[sl], axis=0),
        "item_types": state.item_types[sl].copy(),
        "items_present": state.present[sl].astype(np.int8),
        "known_types": known.astype(np.int8),
        "known_values": np.where(known, state.values[sl], 0.0),
        "history": state.history[sl].copy(),
        "inventory": state.inventory[sl, None].copy(),  # float64, (..., 1)
        "goal": goal,
        "steps": state.steps[sl, None].copy(),  # int64, (..., 1)
    }


class SlotObserver:
    """Observations of one slot, step after step, as fresh arrays of one C record.

    The current observation is one record in a ``bytearray``: :meth:`reset` fills it from
    :func:`observe`, and the single env's compiled step keeps it in step through :attr:`record`
    (see :func:`benchmark.core.rules.single_stepper`). Every observation returned is a dict of views
    of a fresh copy of that record: one allocation a step, twelve arrays with the keys, dtypes,
    shapes and values of :func:`observe`, and no memory shared with any other observation
    (gymnasium requires that).
    """

    def __init__(self, layout: Layout) -> None:
        self._dtype = record_dtype(layout)
        self._bytes = bytearray(self._dtype.itemsize)
        self._bind()

    def _bind(self) -> None:
        self.record = np.ndarray((1,), self._dtype, self._bytes)  # the current observation
        self._views = operator.itemgetter(*OBS_KEYS)
        self._fields = self._views(self.record[0])  # views of the record's fields, to write

    def __getstate__(self) -> dict:
        return {"dtype": self._dtype, "bytes": self._bytes}

    def __setstate__(self, d: dict) -> None:
        self._dtype, self._bytes = d["dtype"], d["bytes"]
        self._bind()

    def reset(self, state: State, index: int = 0) -> dict[str, np.ndarray]:
        """Start over from slot ``index`` of ``state`` (a new episode); its first observation."""
        for field, v in zip(self._fields, self._views(observe(state, index)), strict=True):
            field[...] = v
        return self.observe()

    def observe(self) -> dict[str, np.ndarray]:
        """The current observation, as fresh arrays."""
        (
            position,
            start,
            walls,
            item_positions,
            item_types,
            items_present,
            known_types,
            known_values,
            history,
            inventory,
            goal,
            steps,
        ) = self._views(np.ndarray((), self._dtype, self._bytes.copy()))
        return {
            "position": position,
            "start": start,
            "walls": walls,
            "item_positions": item_positions,
            "item_types": item_types,
            "items_present": items_present,
            "known_types": known_types,
            "known_values": known_values,
            "history": history,
            "inventory": inventory,
            "goal": goal,
            "steps": steps,
        }
