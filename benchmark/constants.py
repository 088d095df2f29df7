"""Lookup tables and fixed numbers shared by every part of RecallGrid."""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """The five primitive actions."""

    UP = 0
    DOWN = 1
    LEFT = 2
    RIGHT = 3
    RECALL = 4


NUM_ACTIONS = len(Action)
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))  # (d_row, d_col) for UP, DOWN, LEFT, RIGHT

ITEM_TYPES = ("apple", "banana", "carrot", "cherry", "grape")
NUM_TYPES = len(ITEM_TYPES)

# Layout legend: one character a tile.
WALL = "#"
FLOOR = "."
START = "S"
ITEM_CHAR_TO_TYPE = {"a": 0, "b": 1, "c": 2, "h": 3, "g": 4}
TYPE_TO_ITEM_CHAR = {v: k for k, v in ITEM_CHAR_TO_TYPE.items()}
LEGEND = f"'{WALL}' wall, '{FLOOR}' floor, '{START}' start, " + ", ".join(
    f"'{c}' {ITEM_TYPES[t]}" for c, t in ITEM_CHAR_TO_TYPE.items()
)

# Values are rounded to multiples of 1/VALUE_QUANTUM so that every inventory, summed in any
# order, is exact in float64: the core, the solver and the scorer then agree to the bit.
VALUE_QUANTUM = 256

# Values are clipped to [-VALUE_LIMIT, VALUE_LIMIT] so that the observation space is bounded.
VALUE_LIMIT = 10_000.0

# Upper bound on items per layout: the exact solver searches (cell, set of collected items).
MAX_ITEMS = 12

# Subgoal codes reported by policies: an item index >= 0, or these.
SUBGOAL_NONE = -2
SUBGOAL_RECALL = -1
