"""The agent's side of the core in plain numpy: the observation keys, one observation as a C
record, and the check of an action; what a policy's process needs, without numba or gymnasium.

:func:`benchmark.core.observation.observation_space` gives the same keys, dtypes and shapes as a
gymnasium space (a test holds the two together).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmark.constants import NUM_ACTIONS, NUM_TYPES
from benchmark.maps.layouts import Layout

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


def observation_fields(layout: Layout) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """Each observation key's (dtype, shape) for ``layout``, in ``OBS_KEYS`` order."""
    board = layout.board
    n, h = board.num_items, layout.history_length
    i8, i64, f64 = np.dtype(np.int8), np.dtype(np.int64), np.dtype(np.float64)
    return {
        "position": (i64, (2,)),
        "start": (i64, (2,)),
        "walls": (i8, (board.rows, board.cols)),
        "item_positions": (i64, (n, 2)),
        "item_types": (i64, (n,)),
        "items_present": (i8, (n,)),
        "known_types": (i8, (NUM_TYPES,)),
        "known_values": (f64, (NUM_TYPES,)),
        "history": (f64, (NUM_TYPES, h)),
        "inventory": (f64, (1,)),
        "goal": (f64, (1,)),
        "steps": (i64, (1,)),
    }


def record_dtype(layout: Layout) -> np.dtype:
    """One observation as a C record: the 8-byte fields first, so that every field is aligned.

    The single env keeps its observation in one such record, and the scorer sends observations
    to a policy's process as its bytes (:mod:`benchmark.policies.wire`)."""
    fields = [(k, dt, shape) for k, (dt, shape) in observation_fields(layout).items()]
    fields.sort(key=lambda f: -f[1].itemsize)  # stable: OBS_KEYS order within a size
    return np.dtype(fields)


def check_action(action: Any) -> int:
    """``action`` as an int in 0-4, or ``ValueError`` saying what was wrong with it."""
    if (type(action) is int or type(action) is np.int64) and 0 <= action < NUM_ACTIONS:
        return int(action)
    if isinstance(action, bool | np.bool_) or action is None:
        raise ValueError(f"invalid action {action!r}: expected an integer in 0-{NUM_ACTIONS - 1}")
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = action.item()
    if not isinstance(action, int | np.integer) or not 0 <= action < NUM_ACTIONS:
        raise ValueError(
            f"invalid action {action!r} of type {type(action).__name__}: "
            f"expected an integer in 0-{NUM_ACTIONS - 1}"
        )
    return int(action)


__all__ = ["OBS_KEYS", "check_action", "observation_fields", "record_dtype"]
