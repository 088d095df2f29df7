"""The rules of RecallGrid, in one place, on a batch of maps stepped at once.

Everything that moves the agent, picks up items, recalls or pays rewards is here; the gymnasium
env, the vector env, the experts, the recorder and the scorer all call :func:`step`. A single env
is a batch of one (:func:`single_state`), stepped through :func:`single_stepper`, which runs the
same compiled kernel and then mirrors what the step changed into the env's observation record.
That mirror lives here, beside the kernel it is compiled with (a cached numba kernel does not
notice changes to other files); :func:`benchmark.core.observation.observe` still defines what the
agent sees, and the tests hold the mirror equal to it after every step.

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

from benchmark.constants import NUM_ACTIONS, NUM_TYPES
from benchmark.maps.generator import Map, MapBatch
from benchmark.maps.layouts import Layout

RECALL = 4
SEED_LIMIT = 2**63  # the map seeds a state can hold (int64)

# Rewards, exactly the paper's section 3.1. Here, beside the kernels that pay them: a cached
# numba kernel keeps the values of the globals it read, and only notices changes to its own file.
REWARD_RECALL = -1.0
REWARD_NEW_TYPE = 1.0
REWARD_KNOWN_TYPE = 0.1
REWARD_GOAL = 10.0
REWARD_STEP = -0.5


# Per-slot scalars live in one record array and a step's outputs in another, so that the
# compiled kernel takes few arguments: its call overhead, not its work, bounds a single env.
SLOT_FIELDS = [
    ("seed", np.int64),  # map seed
    ("pos", np.int64),  # agent cell
    ("start", np.int64),  # initial cell (recall target)
    ("steps", np.int64),  # steps taken, recalls included
    ("recalls", np.int64),
    ("inventory", np.float64),  # sum of the values of collected items
    ("done", np.bool_),  # terminated or truncated
]
TRANSITION_FIELDS = [
    ("reward", np.float64),
    ("terminated", np.bool_),  # goal score reached
    ("truncated", np.bool_),  # horizon reached without the goal
    ("picked", np.int64),  # item index picked up this step, -1 for none
    ("revealed", np.bool_),  # the pickup revealed a type for the first time
]
# Aligned, so that a single env's record, which starts with these fields, has them at the same
# offsets (see single_state).
SLOT_DTYPE = np.dtype(SLOT_FIELDS, align=True)
TRANSITION_DTYPE = np.dtype(TRANSITION_FIELDS)
# A batch's cell table holds item indices (< MAX_ITEMS) or -1: as int8 it is an eighth of int64's
# size, and at batch 4096 the core steps some 50% faster (scripts/bench_core.py).
CELL_ITEM_DTYPE = np.int8


@dataclass
class State:
    """A batch of ``B`` episodes of one layout. ``values`` is hidden from the agent."""

    layout: Layout
    move: np.ndarray  # (cells, 4) int64: static move table of the layout
    slots: np.ndarray  # (B,) SLOT_DTYPE: per-episode scalars, also as the properties below
    item_cells: np.ndarray  # (B, N) int64
    item_types: np.ndarray  # (B, N) int64
    cell_item: np.ndarray  # (B, cells) int8 (int64 in a single state): item at each cell, or -1
    present: np.ndarray  # (B, N) bool: item still on the board
    known: np.ndarray  # (B, NUM_TYPES) bool: type's current value revealed
    values: np.ndarray  # (B, NUM_TYPES) float64: hidden current values
    history: np.ndarray  # (B, NUM_TYPES, H) float64: visible past values, oldest first
    # A single env's state (see single_state) keeps slots, cell_item, item_types, present, known
    # and values as views of this one (1,) record, which its compiled step takes; else None.
    record: np.ndarray | None = None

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
        """An independent snapshot, as plain arrays (the layout and move table are shared, being
        immutable)."""
        kw: dict[str, Any] = {
            f.name: (v.copy() if isinstance(v, np.ndarray) and f.name != "move" else v)
            for f in fields(self)
            for v in (getattr(self, f.name),)
        }
        kw["record"] = None
        return State(**kw)

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        if self.record is not None:  # pickled arrays lose their views: rebuilt on unpickling
            for k in _RECORD_VIEWS:
                del d[k]
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        if self.record is not None:
            self.__dict__.update(_record_views(self.record))


def init_state(layout: Layout, maps: Sequence[Map] | MapBatch) -> State:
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
        cell_item=np.full((b, cells), -1, CELL_ITEM_DTYPE),
        present=np.ones((b, n), bool),
        known=np.zeros((b, NUM_TYPES), bool),
        values=np.zeros((b, NUM_TYPES), np.float64),
        history=np.zeros((b, NUM_TYPES, layout.history_length), np.float64),
    )
    reset_slots(state, np.arange(b), maps)
    return state


def reset_slots(
    state: State, slots: np.ndarray | Sequence[int], maps: Sequence[Map] | MapBatch
) -> None:
    """Start a new episode in each of ``slots`` on the matching map (``maps`` a sequence of
    ``Map`` or one :class:`~benchmark.maps.generator.MapBatch`, whose slots must differ)."""
    if isinstance(maps, MapBatch):
        _reset_from_batch(state, np.asarray(slots, np.int64), maps)
        return
    layout = state.layout
    for slot, m in zip(np.asarray(slots).tolist(), maps, strict=True):
        if m.layout != layout.key or m.item_cells.shape != (layout.board.num_items,):
            raise ValueError(f"map of layout {m.layout!r} given to a {layout.key!r} batch")
        if m.seed >= SEED_LIMIT:
            raise ValueError(f"map seed {m.seed} does not fit the state's int64 (seeds < 2**63)")
        state.slots[slot] = (m.seed, m.start_cell, m.start_cell, 0, 0, 0.0, False)
        state.item_cells[slot] = m.item_cells
        state.item_types[slot] = m.item_types
        state.cell_item[slot] = -1
        state.cell_item[slot, m.item_cells] = np.arange(len(m.item_cells))
        state.present[slot] = True
        state.known[slot] = False
        state.values[slot] = m.values
        state.history[slot] = m.history


def _reset_from_batch(state: State, slots: np.ndarray, batch: MapBatch) -> None:
    """:func:`reset_slots` from the arrays of a batch of maps, a numpy operation per field."""
    layout = state.layout
    if batch.layout.key != layout.key or batch.item_cells.shape[1:] != (layout.board.num_items,):
        raise ValueError(f"maps of layout {batch.layout.key!r} given to a {layout.key!r} batch")
    if slots.shape != (len(batch),):
        raise ValueError(f"{len(batch)} maps for {slots.size} slots")
    if len(np.unique(slots)) != len(slots):
        raise ValueError("a batch of maps resets each slot once")
    if batch.seeds.dtype != np.int64:  # a seed from 2**63 on: the batch holds Python ints
        big = next(seed for seed in batch.seeds.tolist() if seed >= SEED_LIMIT)
        raise ValueError(f"map seed {big} does not fit the state's int64 (seeds < 2**63)")
    s = state.slots
    s["seed"][slots] = batch.seeds
    s["pos"][slots] = s["start"][slots] = batch.start_cells
    s["steps"][slots] = s["recalls"][slots] = 0
    s["inventory"][slots] = 0.0
    s["done"][slots] = False
    state.item_cells[slots] = batch.item_cells
    state.item_types[slots] = layout.board.item_types
    state.cell_item[slots] = -1
    n = batch.item_cells.shape[1]
    state.cell_item[slots[:, None], batch.item_cells] = np.arange(n)
    state.present[slots] = True
    state.known[slots] = False
    state.values[slots] = batch.values
    state.history[slots] = batch.history


def pickup_on_goal(layout: Layout) -> float:
    """What the goal step keeps of its pickup's reward, on top of ``REWARD_GOAL``: all of it in
    -v0 (+11 or +10.1), none from -v1 on (+10 alone, as the paper's reward list and its own
    greedy figures have it)."""
    return 1.0 if layout.version == 0 else 0.0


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
        pickup_on_goal(state.layout),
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


def single_state(layout: Layout, m: Map) -> State:
    """A fresh batch of one on map ``m``, as :func:`init_state` gives, whose per-slot arrays
    are views of one record (``State.record``), so that :func:`single_stepper` hands the compiled
    kernel one array instead of nine: the single env's hot loop is bound by that call."""
    board = layout.board
    n, cells = board.num_items, board.num_cells
    record = np.zeros(
        1,
        np.dtype(
            [
                *SLOT_FIELDS,  # at SLOT_DTYPE's offsets
                *TRANSITION_FIELDS,  # the step's outputs
                ("goal", np.float64),
                ("pickup_on_goal", np.float64),
                ("horizon", np.int64),
                ("cols", np.int64),
                ("action", np.int64, (1,)),
                ("move", np.int64, (cells, 4)),
                ("cell_item", np.int64, (cells,)),
                ("item_types", np.int64, (n,)),
                ("present", np.uint8, (n,)),  # numba's records hold no bool arrays: viewed as bool
                ("known", np.uint8, (NUM_TYPES,)),
                ("values", np.float64, (NUM_TYPES,)),
            ],
            align=True,
        ),
    )
    record["goal"], record["horizon"] = layout.goal_score, layout.horizon
    record["pickup_on_goal"] = pickup_on_goal(layout)
    record["cols"] = board.cols
    record["move"] = board.move
    state = State(
        layout=layout,
        move=board.move,
        item_cells=np.zeros((1, n), np.int64),
        history=np.zeros((1, NUM_TYPES, layout.history_length), np.float64),
        record=record,
        **_record_views(record),
    )
    reset_slots(state, (0,), (m,))
    return state


_RECORD_VIEWS = ("slots", "cell_item", "item_types", "present", "known", "values")


def _record_views(record: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "slots": np.ndarray((1,), SLOT_DTYPE, record.view(np.uint8)),  # its first fields
        "cell_item": record["cell_item"],
        "item_types": record["item_types"],
        "present": record["present"].view(np.bool_),
        "known": record["known"].view(np.bool_),
        "values": record["values"],
    }


def single_stepper(state: State, view: np.ndarray) -> Callable[[int], tuple]:
    """A function stepping a :func:`single_state` with one action, for a single env's hot loop.

    ``f(action)`` runs the compiled kernel of :func:`step` and returns ``(status, reward,
    terminated, truncated, picked, revealed, steps, recalls, inventory)`` as Python scalars, the
    last three after the step. ``status`` is 0 for a step taken, 1 for an action outside 0-4 and
    2 for an episode already ended; both leave the state untouched. ``action`` must be an
    ``int`` or ``np.int64`` in the int64 range.

    ``view`` is a (1,) record the kernel keeps in step with what the agent sees of the slot: its
    fields ``position`` (row, col), ``steps``, ``items_present``, ``known_types``,
    ``known_values`` (the value of each type once known) and ``inventory``, which the single env's
    observation record has (:class:`benchmark.core.observation.SlotObserver`); it is not read.

    The compiled entry point is called directly with its arrays bound once here, which skips
    numba's per-call type dispatch (half the cost of a call).
    """
    record = state.record
    if record is None:
        raise ValueError("single_stepper needs a state made by single_state")
    arrays = (record, view)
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
        sig = (numba.typeof(record), numba.typeof(view), numba.int64)
        entry = _ENTRY_POINTS[key] = _step_one_kernel.compile(sig)
    return functools.partial(entry, record, view)


_ENTRY_POINTS: dict[tuple, Callable] = {}


@numba.njit(cache=True, inline="always")  # inlined into _step_one_kernel; Python calls it as is
def _step_kernel(
    move, goal, pickup_on_goal, horizon, actions, slots, cell_item, item_types, present, known,
    values, out,
):  # fmt: skip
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
                if slot.inventory >= goal:  # -v0 keeps the pickup's reward, -v1 does not
                    o.reward = o.reward * pickup_on_goal + REWARD_GOAL
                    o.terminated = True
            else:
                o.reward = REWARD_STEP
        slot.steps += 1
        o.truncated = (not o.terminated) and slot.steps >= horizon
        slot.done = o.terminated or o.truncated
    return -1


@numba.njit(cache=True)
def _step_one_kernel(record, view, a):
    # A batch of one through the batched kernel itself, so that the rules stay in one place;
    # the record's fields stand for the slot and the step's outputs (out), its arrays for rows.
    r = record[0]
    status = 2 if r.done else 0
    if status == 0:
        r.action[0] = a
        n, t, cells = r.item_types.shape[0], r.known.shape[0], r.cell_item.shape[0]
        bad = _step_kernel(
            r.move,
            r.goal,
            r.pickup_on_goal,
            r.horizon,
            r.action,
            record,
            r.cell_item.reshape((1, cells)),
            r.item_types.reshape((1, n)),
            r.present.reshape((1, n)),
            r.known.reshape((1, t)),
            r.values.reshape((1, t)),
            record,
        )
        if bad >= 0:
            status = 1
    if status:
        r.reward, r.terminated, r.truncated, r.picked, r.revealed = 0.0, False, False, -1, False
    else:
        v = view[0]
        v.position[0], v.position[1] = r.pos // r.cols, r.pos % r.cols
        v.steps[0] = r.steps
        if r.picked >= 0:
            k = r.item_types[r.picked]
            v.items_present[r.picked] = 0
            v.known_types[k] = 1
            v.known_values[k] = r.values[k]
            v.inventory[0] = r.inventory
        elif a == RECALL:
            v.items_present[:] = 1
            v.inventory[0] = r.inventory
    return (
        status,
        r.reward,
        r.terminated,
        r.truncated,
        r.picked,
        r.revealed,
        r.steps,
        r.recalls,
        r.inventory,
    )
