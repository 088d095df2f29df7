"""The rules of RecallGrid, in one place, on a batch of maps stepped at once.

Everything that moves the agent, picks up items, recalls or pays rewards is here; the gymnasium
env, the vector env, the experts, the recorder and the scorer all call :func:`step`. A single env
is a batch of one, stepped through :func:`single_stepper`, which runs the same compiled kernel.

``step`` advances the state in place: at batch 4096 a copy would cost more than the step itself.
``State.copy()`` gives an independent snapshot where one is needed.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numba
import numpy as np

from benchmark.constants import (
    NUM_ACTIONS,
    NUM_TYPES,
    REWARD_GOAL,
    REWARD_KNOWN_TYPE,
    REWARD_NEW_TYPE,
    REWARD_RECALL,
    REWARD_STEP,
)
from benchmark.generator import Map
from benchmark.layouts import Layout

RECALL = 4


# Per-slot scalars live in one record array and a step's outputs in another, so that the
# compiled kernel takes few arguments: its call overhead, not its work, bounds a single env.
SLOT_DTYPE = np.dtype(
    [
        ("seed", np.int64),  # map seed
        ("pos", np.int64),  # agent cell
        ("start", np.int64),  # initial cell (recall target)
        ("steps", np.int64),  # steps taken, recalls included
        ("recalls", np.int64),
        ("inventory", np.float64),  # sum of the values of collected items
        ("done", np.bool_),  # terminated or truncated
    ]
)
TRANSITION_DTYPE = np.dtype(
    [
        ("reward", np.float64),
        ("terminated", np.bool_),  # goal score reached
        ("truncated", np.bool_),  # horizon reached without the goal
        ("picked", np.int64),  # item index picked up this step, -1 for none
        ("revealed", np.bool_),  # the pickup revealed a type for the first time
    ]
)


@dataclass
class State:
    """A batch of ``B`` episodes of one layout. ``values`` is hidden from the agent."""

    layout: Layout
    move: np.ndarray  # (cells, 4) int64: static move table of the layout
    slots: np.ndarray  # (B,) SLOT_DTYPE: per-episode scalars, also as the properties below
    item_cells: np.ndarray  # (B, N) int64
    item_types: np.ndarray  # (B, N) int64
    cell_item: np.ndarray  # (B, cells) int64: item index at each cell, -1 for none
    present: np.ndarray  # (B, N) bool: item still on the board
    known: np.ndarray  # (B, NUM_TYPES) bool: type's current value revealed
    values: np.ndarray  # (B, NUM_TYPES) float64: hidden current values
    history: np.ndarray  # (B, NUM_TYPES, H) float64: visible past values, oldest first

    seed = property(lambda self: self.slots["seed"])  # (B,) int64
    pos = property(lambda self: self.slots["pos"])  # (B,) int64
    start = property(lambda self: self.slots["start"])  # (B,) int64
    steps = property(lambda self: self.slots["steps"])  # (B,) int64
    recalls = property(lambda self: self.slots["recalls"])  # (B,) int64
    inventory = property(lambda self: self.slots["inventory"])  # (B,) float64
    done = property(lambda self: self.slots["done"])  # (B,) bool

    @property
    def batch_size(self) -> int:
        return len(self.slots)

    def copy(self) -> State:
        """An independent snapshot (the layout and move table are shared, being immutable)."""
        kw: dict[str, Any] = {
            f.name: (v.copy() if isinstance(v, np.ndarray) and f.name != "move" else v)
            for f in fields(self)
            for v in (getattr(self, f.name),)
        }
        return State(**kw)


def init_state(layout: Layout, maps: Sequence[Map]) -> State:
    """A fresh batch with one slot per map, every episode at its start."""
    if not maps:
        raise ValueError("init_state needs at least one map")
    board = layout.board
    b, n, cells = len(maps), board.num_items, board.num_cells
    state = State(
        layout=layout,
        move=board.move,
        slots=np.zeros(b, SLOT_DTYPE),
        item_cells=np.zeros((b, n), np.int64),
        item_types=np.zeros((b, n), np.int64),
        cell_item=np.full((b, cells), -1, np.int64),
        present=np.ones((b, n), bool),
        known=np.zeros((b, NUM_TYPES), bool),
        values=np.zeros((b, NUM_TYPES), np.float64),
        history=np.zeros((b, NUM_TYPES, layout.history_length), np.float64),
    )
    reset_slots(state, np.arange(b), maps)
    return state


def reset_slots(state: State, slots: np.ndarray | Sequence[int], maps: Sequence[Map]) -> None:
    """Start a new episode in each of ``slots`` on the matching map."""
    layout = state.layout
    for slot, m in zip(np.asarray(slots).tolist(), maps, strict=True):
        if m.layout != layout.name or m.item_cells.shape != (layout.board.num_items,):
            raise ValueError(f"map of layout {m.layout!r} given to a {layout.name!r} batch")
        state.slots[slot] = (m.seed, m.start_cell, m.start_cell, 0, 0, 0.0, False)
        state.item_cells[slot] = m.item_cells
        state.item_types[slot] = m.item_types
        state.cell_item[slot] = -1
        state.cell_item[slot, m.item_cells] = np.arange(len(m.item_cells))
        state.present[slot] = True
        state.known[slot] = False
        state.values[slot] = m.values
        state.history[slot] = m.history


def step(state: State, actions: np.ndarray) -> np.ndarray:
    """Apply one action per slot (0-3 move up/down/left/right, 4 recall); advance ``state``.

    Returns a (B,) ``TRANSITION_DTYPE`` record array: reward, terminated, truncated, picked,
    revealed. A slot whose episode has ended is left as it is (reward 0, its action unread), so
    a batch can be stepped until every episode is done. Raises ``ValueError`` for an action
    outside 0-4 in a live slot; the state is left untouched then.
    """
    if actions.dtype != np.int64 or actions.shape != state.slots.shape:
        actions = np.asarray(actions)
        if actions.shape != state.slots.shape or actions.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be an integer array of shape {state.slots.shape}, "
                f"got {actions.dtype} {actions.shape}"
            )
        actions = actions.astype(np.int64)
    out = np.empty(len(actions), TRANSITION_DTYPE)
    bad = _step_kernel(
        state.move,
        state.layout.goal_score,
        state.layout.horizon,
        actions,
        state.slots,
        state.cell_item,
        state.item_types,
        state.present,
        state.known,
        state.values,
        out,
    )
    if bad >= 0:
        raise ValueError(
            f"slot {bad}: invalid action {int(actions[bad])} (expected 0-{NUM_ACTIONS - 1})"
        )
    return out


def single_stepper(state: State) -> Callable[[int], tuple]:
    """A function stepping a batch of one with one action, for a single env's hot loop.

    ``f(action)`` runs the compiled kernel of :func:`step` and returns ``(status, reward,
    terminated, truncated, picked, revealed, recalled, pos, steps, recalls, inventory)`` as
    Python scalars, the last four after the step. ``status`` is 0 for a step taken, 1 for an
    action outside 0-4 and 2 for an episode already ended; both leave the state untouched.
    ``action`` must be an ``int`` or ``np.int64`` in the int64 range.

    The compiled entry point is called directly with the state's arrays bound once here, which
    skips numba's per-call type dispatch (half the cost of a call). The arrays must therefore not
    be replaced in ``state`` afterwards; writing into them (as :func:`reset_slots` does) is fine.
    """
    if len(state.slots) != 1:
        raise ValueError(f"single_stepper needs a batch of one, got {len(state.slots)}")
    arrays = (
        state.move,
        state.slots,
        state.cell_item,
        state.item_types,
        state.present,
        state.known,
        state.values,
        np.zeros(1, np.int64),  # the action, written by the kernel
        np.empty(1, TRANSITION_DTYPE),
    )
    # numba.typeof of a record array takes ~40 us, so entry points are looked up by what
    # determines an array's numba type: dtype, ndim, layout, writability and alignment.
    key = tuple(
        (
            a.dtype,
            a.ndim,
            a.flags.c_contiguous,
            a.flags.f_contiguous,
            a.flags.writeable,
            a.flags.aligned,
        )
        for a in arrays
    )
    entry = _ENTRY_POINTS.get(key)
    if entry is None:
        move, slots, cell_item, item_types, present, known, values, actions, out = map(
            numba.typeof, arrays
        )
        i64, f64 = numba.int64, numba.float64
        sig = (move, f64, i64, slots, cell_item, item_types, present, known, values, actions, out)
        entry = _ENTRY_POINTS[key] = _step_one_kernel.compile((*sig, i64))
    move, slots, cell_item, item_types, present, known, values, actions, out = arrays
    goal, horizon = float(state.layout.goal_score), int(state.layout.horizon)
    return functools.partial(
        entry,
        move,
        goal,
        horizon,
        slots,
        cell_item,
        item_types,
        present,
        known,
        values,
        actions,
        out,
    )


_ENTRY_POINTS: dict[tuple, Callable] = {}


@numba.njit(cache=True, inline="always")  # inlined into _step_one_kernel; Python calls it as is
def _step_kernel(
    move, goal, horizon, actions, slots, cell_item, item_types, present, known, values, out
):
    n = actions.shape[0]
    # Validate the whole batch first so that an error leaves the state untouched.
    for b in range(n):
        if (actions[b] < 0 or actions[b] > RECALL) and not slots[b].done:
            return b
    for b in range(n):
        a = actions[b]
        slot = slots[b]
        o = out[b]
        o.picked = -1
        o.revealed = False
        o.terminated = False
        o.truncated = False
        if slot.done:
            o.reward = 0.0
            continue
        if a == RECALL:
            slot.pos = slot.start
            present[b, :] = True
            slot.inventory = 0.0
            slot.recalls += 1
            o.reward = REWARD_RECALL
        else:
            cell = move[slot.pos, a]
            slot.pos = cell
            i = cell_item[b, cell]
            if i >= 0 and present[b, i]:
                present[b, i] = False
                t = item_types[b, i]
                slot.inventory += values[b, t]
                o.picked = i
                if known[b, t]:
                    o.reward = REWARD_KNOWN_TYPE
                else:
                    known[b, t] = True
                    o.revealed = True
                    o.reward = REWARD_NEW_TYPE
                if slot.inventory >= goal:
                    o.reward += REWARD_GOAL
                    o.terminated = True
            else:
                o.reward = REWARD_STEP
        slot.steps += 1
        o.truncated = (not o.terminated) and slot.steps >= horizon
        slot.done = o.terminated or o.truncated
    return -1


@numba.njit(cache=True)
def _step_one_kernel(
    move, goal, horizon, slots, cell_item, item_types, present, known, values, actions, out, a
):
    # A batch of one through the batched kernel itself, so that the rules stay in one place.
    slot = slots[0]
    o = out[0]
    status = 2 if slot.done else 0
    if status == 0:
        actions[0] = a
        if (
            _step_kernel(
                move,
                goal,
                horizon,
                actions,
                slots,
                cell_item,
                item_types,
                present,
                known,
                values,
                out,
            )
            >= 0
        ):
            status = 1
    if status:
        o.reward, o.terminated, o.truncated, o.picked, o.revealed = 0.0, False, False, -1, False
    return (
        status,
        o.reward,
        o.terminated,
        o.truncated,
        o.picked,
        o.revealed,
        status == 0 and a == RECALL,
        slot.pos,
        slot.steps,
        slot.recalls,
        slot.inventory,
    )
