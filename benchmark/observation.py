"""What the agent sees: the one door out of the state.

Hidden current values stay in ``State.values``; the observation carries a type's value only once
that type is known (``known_values`` is 0 elsewhere). Every other part of the package builds
observations through :func:`observe`.
"""

from __future__ import annotations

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


def observe(state: State, index: np.ndarray | slice | int | None = None) -> dict[str, np.ndarray]:
    """The observations of the slots ``index`` (all slots if None), as fresh arrays.

    With an integer ``index`` the arrays have no batch dimension (one observation).
    """
    sl = slice(None) if index is None else index
    cols = state.layout.board.cols
    pos = state.pos[sl]
    cells = state.item_cells[sl]
    known = state.known[sl]
    single = np.ndim(pos) == 0
    walls = state.layout.board.walls.astype(np.int8)
    if not single:
        walls = np.broadcast_to(walls, (len(pos), *walls.shape)).copy()
    return {
        "position": np.stack(np.divmod(pos, cols), axis=-1).astype(np.int64),
        "start": np.stack(np.divmod(state.start[sl], cols), axis=-1).astype(np.int64),
        "walls": walls,
        "item_positions": np.stack(np.divmod(cells, cols), axis=-1).astype(np.int64),
        "item_types": state.item_types[sl].copy(),
        "items_present": state.present[sl].astype(np.int8),
        "known_types": known.astype(np.int8),
        "known_values": np.where(known, state.values[sl], 0.0),
        "history": state.history[sl].copy(),
        "inventory": np.asarray(state.inventory[sl], np.float64)[..., None].copy(),
        "goal": np.full((*np.shape(pos), 1), state.layout.goal_score, np.float64),
        "steps": np.asarray(state.steps[sl], np.int64)[..., None].copy(),
    }


class SlotObserver:
    """Observations of one slot, step after step, recomputing only what a step can change.

    Position and steps are rebuilt every step, the rest only after a pickup or a recall; every
    observation it returns is a fresh copy (gymnasium requires that no two share an array).
    """

    def __init__(self, state: State, index: int = 0) -> None:
        self._state, self._b = state, index
        self._cols = state.layout.board.cols
        self._last = observe(state, index)

    def observe(self, changed: bool) -> dict[str, np.ndarray]:
        """The slot's current observation; ``changed`` says a pickup or recall happened."""
        s, b = self._state, self._b
        _, pos, _, steps, _, inventory, _ = s.slots[b].item()
        last = self._last
        if changed:
            known = s.known[b]
            last["items_present"] = s.present[b].astype(np.int8)
            last["known_types"] = known.astype(np.int8)
            last["known_values"] = np.where(known, s.values[b], 0.0)
            last["inventory"] = np.array([inventory], np.float64)
        obs = {k: v.copy() for k, v in last.items()}
        obs["position"] = np.array(divmod(pos, self._cols), np.int64)
        obs["steps"] = np.array([steps], np.int64)
        return obs
