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
from benchmark.layouts import Layout
from benchmark.rules import State

OBS_KEYS = (
    "position",
    "start",
    "walls",
    "item_positions",
    "item_types",
    "items_present",
    "known_types",
    "known_values",
    "history",
    "inventory",
    "goal",
    "steps",
)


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
    single = np.ndim(pos) == 0
    walls = board.walls.astype(np.int8)
    if not single:
        walls = np.broadcast_to(walls, (len(pos), *walls.shape)).copy()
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
        "inventory": np.asarray(state.inventory[sl], np.float64)[..., None].copy(),
        "goal": np.full((*np.shape(pos), 1), state.layout.goal_score, np.float64),
        "steps": np.asarray(state.steps[sl], np.int64)[..., None].copy(),
    }


def _record_dtype(space: spaces.Dict) -> np.dtype:
    """One observation as a C record: the 8-byte fields first, so that every field is aligned."""
    fields = [(k, np.dtype(space[k].dtype), space[k].shape) for k in OBS_KEYS]
    fields.sort(key=lambda f: -f[1].itemsize)  # stable: OBS_KEYS order within a size
    return np.dtype(fields)


class SlotObserver:
    """Observations of one slot, step after step, updating only what a step changed.

    The current observation is one C record in a ``bytearray``, which :func:`observe` fills at
    each reset and :meth:`step` updates in place (position and steps; items, known types and
    values and inventory after a pickup or a recall). Every observation returned is a dict of
    views of a fresh copy of that record: one allocation a step, twelve arrays with the keys,
    dtypes, shapes and values of :func:`observe`, and no memory shared with any other
    observation (gymnasium requires that).
    """

    def __init__(self, state: State, index: int = 0) -> None:
        self._dtype = _record_dtype(observation_space(state.layout))
        self._bytes = bytearray(self._dtype.itemsize)
        self._bind()
        self.reset(state, index)

    def _bind(self) -> None:
        fields = self._dtype.fields
        assert fields is not None
        for k in ("position", "steps", "inventory", "known_values"):
            assert fields[k][0].base.itemsize == 8 and fields[k][1] % 8 == 0, k
        self._record = np.ndarray((), self._dtype, self._bytes)
        self._views = operator.itemgetter(*OBS_KEYS)
        # Scalar writes through memoryviews cost half of numpy's item assignment.
        wide = memoryview(self._bytes)[: self._dtype.itemsize // 8 * 8]  # the 8-byte fields
        self._i64, self._f64 = wide.cast("q"), wide.cast("d")
        self._row = fields["position"][1] // 8  # index of the row in _i64, the column follows
        self._step_at = fields["steps"][1] // 8
        self._inv_at = fields["inventory"][1] // 8
        self._kv_at = fields["known_values"][1] // 8
        self._present_at = fields["items_present"][1]
        self._kt_at = fields["known_types"][1]
        n = self._dtype["items_present"].shape[0]
        self._all_present = slice(self._present_at, self._present_at + n), b"\x01" * n

    def __getstate__(self) -> dict:
        return {"dtype": self._dtype, "bytes": self._bytes, "state": self._state, "b": self._b}

    def __setstate__(self, d: dict) -> None:
        self._dtype, self._bytes = d["dtype"], d["bytes"]
        self._state, self._b, self._cols = d["state"], d["b"], d["state"].layout.board.cols
        self._bind()

    def reset(self, state: State, index: int = 0) -> dict[str, np.ndarray]:
        """Start over from slot ``index`` of ``state`` (a new episode); its first observation."""
        self._state, self._b, self._cols = state, index, state.layout.board.cols
        for k, v in observe(state, index).items():
            self._record[k] = v
        return self.observe()

    def observe(self) -> dict[str, np.ndarray]:
        """The current observation, as fresh arrays."""
        fresh = np.ndarray((), self._dtype, self._bytes.copy())
        return dict(zip(OBS_KEYS, self._views(fresh), strict=True))

    def step(
        self, pos: int, steps: int, picked: int, recalled: bool, inventory: float
    ) -> dict[str, np.ndarray]:
        """The observation after a step of :func:`benchmark.rules.step` that left the agent at
        cell ``pos`` after ``steps`` steps with ``inventory``, having picked up item ``picked``
        (-1 for none) or ``recalled``."""
        i64 = self._i64
        i64[self._row], i64[self._row + 1] = divmod(pos, self._cols)
        i64[self._step_at] = steps
        if picked >= 0:
            s, b = self._state, self._b
            t = int(s.item_types[b, picked])
            self._bytes[self._present_at + picked] = 0
            self._bytes[self._kt_at + t] = 1
            self._f64[self._kv_at + t] = s.values[b, t]
            self._f64[self._inv_at] = inventory
        elif recalled:
            where, ones = self._all_present
            self._bytes[where] = ones
            self._f64[self._inv_at] = inventory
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
            inv,
            goal,
            steps_,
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
            "inventory": inv,
            "goal": goal,
            "steps": steps_,
        }
