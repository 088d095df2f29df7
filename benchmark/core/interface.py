"""The agent's side of the core in plain numpy: the observation keys, one observation as a C
record, the check of an action and a policy's own seed; what a policy's process needs, without
numba or gymnasium.

:func:`benchmark.core.observation.observation_space` gives the same keys, dtypes and shapes as a
gymnasium space (a test holds the two together).
"""

from __future__ import annotations

import hashlib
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


def observation_seed(observation: dict[str, np.ndarray]) -> int:
    """A 63-bit seed for a policy's own randomness, from the first observation of an episode.

    The same map gives the same seed on any machine, and no map identity is needed: built-in
    policies that draw random numbers (random, belief) seed themselves with it, so that their
    scores are reproducible though the scorer tells no policy which map it plays.
    """
    h = hashlib.blake2b(digest_size=8)
    for key in ("history", "position", "item_positions", "item_types"):
        v = np.asarray(observation[key])
        h.update(np.ascontiguousarray(v, v.dtype.newbyteorder("<")).tobytes())
    return int.from_bytes(h.digest(), "little") >> 1


__all__ = ["OBS_KEYS", "check_action", "observation_fields", "observation_seed", "record_dtype"]
