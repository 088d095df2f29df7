"""What a recording holds: its topics, JSON schemas and step messages, and the board frames.

MCAP topics
-----------
Log times are synthetic but real clock values, the same for every run of the same episodes (so
a resumed run's file equals an uninterrupted one's): the run starts at ``EPOCH_NS``
(2025-01-01T00:00:00Z), ``STEP_NS`` (0.1 s) per step, each episode ``EPISODE_GAP_STEPS`` steps
after the previous one's end. Step ``k`` of an episode is at ``t0 + k * STEP_NS``: the state the
agent saw before its ``k``-th action. Publish times equal log times, and the protobuf
``timestamp`` fields (``foxglove.RawImage``, ``foxglove.Log``) hold the log time.

JSON-schema channels (``message_encoding: json``; decode with :func:`decoder_factories`):

- ``/recallgrid/run`` (once, first): ``run_name``, ``run_meta`` (as given), ``layout`` (the
  layout file's text), ``versions`` (recallgrid, mcap, foxglove-sdk, rerun-sdk, numpy, python).
  The same, flattened to strings, is the MCAP metadata record ``recallgrid.run``.
- ``/recallgrid/episode`` (at ``t0``): ``episode`` (index in the run), ``meta`` (from
  ``EpisodeLog.meta``: layout, map index, map seed, evaluation set and its checksum, policy,
  versions), ``start_cell``, ``item_cells``, ``item_types``, ``optimal_length``,
  ``observation_spec`` (key -> [dtype, shape]).
- ``/recallgrid/step`` (one per step): ``episode``, ``step``, ``observation`` (what the agent
  saw, each array as nested JSON lists; absent when the run kept no observations), ``action``,
  ``reward``, ``subgoal``, ``picked``, ``revealed``, ``inventory`` (after the step),
  ``position`` (agent cell after the step).
- ``/recallgrid/hidden`` (once per episode at ``t0``, as the values do not change within it;
  channel metadata ``hidden: true``): ``episode``, ``values``: the true current value of each
  item type. For viewers, never agents.
- ``/recallgrid/event`` (at the step after the one it describes): ``episode``, ``step``,
  ``kind`` (``reveal`` | ``recall``), ``item``, ``item_type``, ``value``.
- ``/recallgrid/episode_end`` (at ``t0 + steps * STEP_NS``): ``episode``, ``success``,
  ``status``, ``message``, ``final_observations`` (observations past the last action, usually
  the one after it), ``record`` (``EpisodeLog.record()``, for convenience).

Foxglove well-known schemas (protobuf, encoded by foxglove-sdk, so Foxglove and
``rerun mcap convert`` display them as an image and a text log):

- ``/recallgrid/grid`` — ``foxglove.RawImage`` (``rgb8``, ``IMAGE_CELL`` = 16 pixels a cell,
  ``frame_id`` ``grid``): the board at each step, colours of :mod:`benchmark.envs.render`, plus
  the final state; an item whose type's value is known fills its cell and shows the value.
- ``/recallgrid/log`` — ``foxglove.Log``: episode starts and ends, reveals and recalls.

Protobuf, for plots (Foxglove plots its fields; ``rerun mcap convert`` types them as a struct
component ``recallgrid.StepStats:message`` on ``/recallgrid/stats``):

- ``/recallgrid/stats`` — ``recallgrid.StepStats`` (:data:`STATS_FIELDS`, schema
  :func:`stats_descriptor`), one message at ``t0 + k * STEP_NS`` for each ``k`` in ``0..steps``:
  the state after ``k`` steps: ``episode``, ``step``, ``action``, ``reward``, ``return``,
  ``inventory``, ``recalls``, ``subgoal``, ``position``, ``known_types``.

A Foxglove layout for these topics ships in the package: :func:`foxglove_layout`.

The files themselves are written by :mod:`benchmark.recording.mcap_writer` and
:mod:`benchmark.recording.rrd_writer` and read back by :mod:`benchmark.recording.reader`.
"""

from __future__ import annotations

import json
import math
import platform
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import ITEM_TYPES, SUBGOAL_NONE
from benchmark.envs.render import AGENT_RGB, FLOOR_RGB, START_RGB, TYPE_COLORS, WALL_RGB
from benchmark.maps.layouts import Layout
from benchmark.recording.episode import EpisodeLog

STEP_NS = 100_000_000  # synthetic log time of one step: 10 steps a second in players
EPOCH_NS = 1_735_689_600_000_000_000  # 2025-01-01T00:00:00Z: a run's first log time (fixed)
EPISODE_GAP_STEPS = 2  # steps of log time between one episode's end and the next one's start
RECALL = 4
IMAGE_CELL = 16  # pixels per cell of the /recallgrid/grid frames (room for an item's value)
BLUEPRINT_TABS = 8  # episodes given a tab in the default Rerun blueprint

TOPIC_RUN = "/recallgrid/run"
TOPIC_EPISODE = "/recallgrid/episode"
TOPIC_STEP = "/recallgrid/step"
TOPIC_HIDDEN = "/recallgrid/hidden"
TOPIC_EVENT = "/recallgrid/event"
TOPIC_EPISODE_END = "/recallgrid/episode_end"
TOPIC_GRID = "/recallgrid/grid"
TOPIC_LOG = "/recallgrid/log"
TOPIC_STATS = "/recallgrid/stats"

# Segmentation classes of the Rerun board (and the annotation context).
CLASS_FLOOR, CLASS_WALL, CLASS_START, CLASS_AGENT, CLASS_ITEM0 = 0, 1, 2, 3, 10


def _obj(props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": props,
        "required": required if required is not None else list(props),
    }


_INT, _NUM, _BOOL, _STR = ({"type": t} for t in ("integer", "number", "boolean", "string"))
_INTS = {"type": "array", "items": _INT}
_NUMS = {"type": "array", "items": _NUM}
_ANY_OBJ = {"type": "object"}

# (topic, schema name, JSON schema, channel metadata)
JSON_CHANNELS: tuple[tuple[str, str, dict[str, Any], dict[str, str]], ...] = (
    (
        TOPIC_RUN,
        "recallgrid.Run",
        _obj({"run_name": _STR, "run_meta": _ANY_OBJ, "layout": _STR, "versions": _ANY_OBJ}),
        {},
    ),
    (
        TOPIC_EPISODE,
        "recallgrid.Episode",
        _obj(
            {
                "episode": _INT,
                "meta": _ANY_OBJ,
                "start_cell": _INT,
                "item_cells": _INTS,
                "item_types": _INTS,
                "optimal_length": _INT,
                "observation_spec": _ANY_OBJ,
            }
        ),
        {},
    ),
    (
        TOPIC_STEP,
        "recallgrid.Step",
        _obj(
            {
                "episode": _INT,
                "step": _INT,
                "observation": _ANY_OBJ,
                "action": _INT,
                "reward": _NUM,
                "subgoal": _INT,
                "picked": _INT,
                "revealed": _BOOL,
                "inventory": _NUM,
                "position": _INT,
            },
            ["episode", "step", "action", "reward", "subgoal", "picked", "revealed"],
        ),
        {},
    ),
    (
        TOPIC_HIDDEN,
        "recallgrid.HiddenValues",
        _obj({"episode": _INT, "values": _NUMS}),
        {"hidden": "true", "note": "true item-type values: for viewers, never for agents"},
    ),
    (
        TOPIC_EVENT,
        "recallgrid.Event",
        _obj(
            {
                "episode": _INT,
                "step": _INT,
                "kind": {"type": "string", "enum": ["reveal", "recall"]},
                "item": _INT,
                "item_type": _INT,
                "value": _NUM,
            }
        ),
        {},
    ),
    (
        TOPIC_EPISODE_END,
        "recallgrid.EpisodeEnd",
        _obj(
            {
                "episode": _INT,
                "success": _BOOL,
                "status": _STR,
                "message": _STR,
                "final_observations": {"type": "array", "items": _ANY_OBJ},
                "record": _ANY_OBJ,
            }
        ),
        {},
    ),
)


# /recallgrid/stats: recallgrid.StepStats, a protobuf message of fixed-width fields only, so that
# every message of an episode is one row of a packed numpy record array (tag byte, then value).
# (field name, protobuf type, numpy dtype); field numbers are 1, 2, ... in this order.
STATS_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("episode", "fixed32", "<u4"),  # index of the episode in the run
    ("step", "fixed32", "<u4"),  # steps taken so far (recalls included)
    ("action", "sfixed32", "<i4"),  # the last action (0-3 move, 4 recall); -1 before the first
    ("reward", "double", "<f8"),  # the last step's reward (0 before the first)
    ("return", "double", "<f8"),  # the sum of the rewards so far
    ("inventory", "double", "<f8"),  # after the last step
    ("recalls", "fixed32", "<u4"),  # recalls so far
    ("subgoal", "sfixed32", "<i4"),  # the subgoal reported with the last action
    ("position", "fixed32", "<u4"),  # the agent's cell
    ("known_types", "fixed32", "<u4"),  # item types whose value is revealed so far
)
_WIRE = {"fixed32": 5, "sfixed32": 5, "double": 1}
STATS_DTYPE = np.dtype(
    [
        (f"_tag{i}", "u1") if j == 0 else (name, dt)
        for i, (name, _, dt) in enumerate(STATS_FIELDS, start=1)
        for j in (0, 1)
    ]
)  # packed: no padding, like the protobuf wire format


def stats_descriptor() -> bytes:
    """The ``recallgrid.StepStats`` schema: a serialized ``google.protobuf.FileDescriptorSet``."""
    from google.protobuf import descriptor_pb2 as d

    f = d.FieldDescriptorProto
    types = {"fixed32": f.TYPE_FIXED32, "sfixed32": f.TYPE_SFIXED32, "double": f.TYPE_DOUBLE}
    fd = d.FileDescriptorProto(
        name="recallgrid/step_stats.proto", package="recallgrid", syntax="proto3"
    )
    msg = fd.message_type.add(name="StepStats")
    for number, (name, kind, _) in enumerate(STATS_FIELDS, start=1):
        msg.field.add(name=name, number=number, type=types[kind], label=f.LABEL_OPTIONAL)
    return d.FileDescriptorSet(file=[fd]).SerializeToString(deterministic=True)


def step_stats(index: int, ep: EpisodeLog) -> np.ndarray:
    """(steps + 1,) ``STATS_DTYPE``: the ``/recallgrid/stats`` message before the first step and
    after each one; ``.tobytes()`` of a row is the protobuf encoding of its message (every field
    written, defaults too, as the wire format allows)."""
    n = len(ep.actions)
    out = np.zeros(n + 1, STATS_DTYPE)
    for number, (_, kind, _) in enumerate(STATS_FIELDS, start=1):
        out[f"_tag{number}"] = (number << 3) | _WIRE[kind]
    actions = np.asarray(ep.actions, np.int64)
    out["episode"] = index
    out["step"] = np.arange(n + 1)
    out["action"] = np.concatenate([[-1], actions])
    out["reward"][1:] = ep.rewards
    out["return"][1:] = np.cumsum(np.asarray(ep.rewards, np.float64))
    out["inventory"][1:] = ep.inventory
    out["recalls"][1:] = np.cumsum(actions == RECALL)
    out["subgoal"] = np.concatenate([[SUBGOAL_NONE], np.asarray(ep.subgoals, np.int64)])
    out["position"] = agent_cells(ep)
    out["known_types"][1:] = np.cumsum(np.asarray(ep.revealed, bool))
    return out


def stamp(t: int) -> tuple[int, int]:
    """(sec, nsec) of a log time, for the protobuf ``timestamp`` fields."""
    return divmod(t, 1_000_000_000)


def foxglove_layout() -> Path:
    """The Foxglove layout file for recordings (board image, log, plots of ``/recallgrid/stats``,
    the episode record): import it in Foxglove with *Layouts > Import from file*."""
    return Path(__file__).with_name("foxglove_layout.json")


def versions() -> dict[str, str]:
    """The versions of the packages that wrote a recording."""
    import mcap
    import rerun

    import benchmark

    def dist(name: str) -> str:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version(name)
        except PackageNotFoundError:
            return "unknown"

    return {
        "recallgrid": benchmark.__version__,
        "mcap": getattr(mcap, "__version__", dist("mcap")),
        "foxglove-sdk": dist("foxglove-sdk"),
        "rerun-sdk": rerun.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def dumps(x: Any) -> str:
    # repr-exact floats (json uses float.__repr__); NaN stays readable by json.loads.
    return json.dumps(x, separators=(",", ":"))


def json_lines(doc: dict[str, Any]) -> str:
    """A JSON object with one member per line (members compact: json's C encoder, no indent)."""
    return "{\n" + ",\n".join(f"  {dumps(k)}: {dumps(v)}" for k, v in doc.items()) + "\n}"


def num_json(x: Any) -> str:
    """A float as JSON, exactly (``repr``); non-finite values as ``json`` writes them."""
    x = float(x)
    return repr(x) if math.isfinite(x) else json.dumps(x)


def array_json(v: np.ndarray) -> str:
    """An array as nested JSON lists (``str`` of the list is JSON, and fast, for these dtypes)."""
    if v.dtype.kind in "iu" or (v.dtype.kind == "f" and np.isfinite(v).all()):
        return str(v.tolist())
    return dumps(np.asarray(v).tolist())


def observations_json(
    obs: list[dict[str, np.ndarray]], cache: dict[tuple[Any, ...], str] | None = None
) -> list[str]:
    """Each observation as a JSON object of nested lists (the ``observation`` of a step).

    Most arrays are equal to the previous step's (bitwise: -0.0 and NaNs are told apart), and
    then their text is reused. ``cache`` (kept by the caller from episode to episode) holds the
    text of arrays seen before: the walls, the goal and the like are the same in many episodes.
    """
    cache = {} if cache is None else cache
    if len(cache) > 4096:
        cache.clear()
    last: dict[str, tuple[bytes, np.dtype, tuple[int, ...], str]] = {}
    out = []
    for o in obs:
        parts = []
        for k, v in o.items():
            b = v.tobytes()
            p = last.get(k)
            if p is None or p[0] != b or p[1] != v.dtype or p[2] != v.shape:
                key = (k, v.dtype.str, v.shape, b)
                text = cache.get(key)
                if text is None:
                    text = cache[key] = f'"{k}":{array_json(v)}'
                last[k] = p = (b, v.dtype, v.shape, text)
            parts.append(p[3])
        out.append("{" + ",".join(parts) + "}")
    return out


def agent_cells(ep: EpisodeLog) -> np.ndarray:
    """(steps + 1,) int64: the agent's cell before each step and after the last one."""
    return np.concatenate([[int(ep.start_cell)], np.asarray(ep.positions, np.int64)])


def items_present(ep: EpisodeLog) -> np.ndarray:
    """(steps + 1, items) bool: the items on the board before each step and after the last one.

    A pickup removes an item until the next recall, which puts every item back.
    """
    actions = np.asarray(ep.actions, np.int64)
    picked = np.asarray(ep.picked, np.int64)
    recall = actions == RECALL
    epoch = np.concatenate([[0], np.cumsum(recall)])  # recalls before each row
    present = np.ones((len(actions) + 1, len(ep.item_cells)), bool)
    for k in np.flatnonzero((picked >= 0) & ~recall).tolist():
        back = int(np.searchsorted(epoch, epoch[k + 1], side="right"))  # the row after a recall
        present[k + 1 : back, picked[k]] = False
    return present


# A 3x5 bitmap font for the item values drawn on the board frames: rows top to bottom, 3 bits
# each (MSB = left column); "." and "-" are narrower.
_FONT = {
    "0": (7, 5, 5, 5, 7),
    "1": (2, 6, 2, 2, 7),
    "2": (7, 1, 7, 4, 7),
    "3": (7, 1, 3, 1, 7),
    "4": (5, 5, 7, 1, 1),
    "5": (7, 4, 7, 1, 7),
    "6": (7, 4, 7, 5, 7),
    "7": (7, 1, 2, 2, 2),
    "8": (7, 5, 7, 5, 7),
    "9": (7, 5, 7, 1, 7),
    "-": (0, 0, 7, 0, 0),
    ".": (0, 0, 0, 0, 2),
}
_GLYPHS = {
    ch: np.array([[(row >> (2 - j)) & 1 for j in range(3)] for row in bits], bool)
    for ch, bits in _FONT.items()
}
_GLYPHS["."] = _GLYPHS["."][:, 1:2]
TEXT_DARK = np.array([0, 0, 0], np.uint8)
TEXT_LIGHT = np.array([255, 255, 255], np.uint8)


def value_label(v: float) -> str:
    """An item value as drawn on the board: one decimal below 10 in magnitude, else whole."""
    if not math.isfinite(v):
        return ""
    text = f"{v:.1f}" if abs(v) < 9.95 else f"{v:.0f}"
    return "0.0" if text == "-0.0" else text


def text_mask(text: str, scale: int = 1) -> np.ndarray:
    """(5 * scale, width) bool: ``text`` (digits, ``-``, ``.``) in the 3x5 font, a column apart."""
    glyphs = [_GLYPHS[ch] for ch in text if ch in _GLYPHS]
    if not glyphs:
        return np.zeros((5 * scale, 0), bool)
    gap = np.zeros((5, 1), bool)
    parts = [p for g in glyphs for p in (g, gap)][:-1]
    mask = np.concatenate(parts, axis=1)
    return np.repeat(np.repeat(mask, scale, axis=0), scale, axis=1)


def text_color(rgb: np.ndarray) -> np.ndarray:
    """Black or white, whichever reads better on ``rgb``."""
    luma = 0.299 * float(rgb[0]) + 0.587 * float(rgb[1]) + 0.114 * float(rgb[2])
    return TEXT_DARK if luma > 140 else TEXT_LIGHT


def known_from(ep: EpisodeLog, num_types: int) -> np.ndarray:
    """(types,) int64: the first frame (row of :func:`board_frames`) in which each type's value is
    known, that is the row after the step that revealed it; ``steps + 1`` if never revealed."""
    n = len(ep.actions)
    out = np.full(num_types, n + 1, np.int64)
    for k, (p, rv) in enumerate(zip(ep.picked, ep.revealed, strict=True)):
        if rv and p >= 0:
            t = int(ep.item_types[p])
            out[t] = min(out[t], k + 1)
    return out


def _board_parts(
    layout: Layout, ep: EpisodeLog, cell: int, values: bool
) -> tuple[np.ndarray, np.ndarray, int]:
    """(background, item tiles, agent inset) of an episode's frames.

    The background is the board without items or agent; ``tiles[i, 0]`` is item ``i``'s cell
    with the item on it, ``tiles[i, 1]`` the same once its value is known (the item fills the cell
    but a pixel; with ``values`` and cells of at least 12 pixels its value is written on it).
    """
    board = layout.board
    colors = np.where(board.walls[..., None], WALL_RGB, FLOOR_RGB).astype(np.uint8)
    sr, sc = divmod(int(ep.start_cell), board.cols)
    colors[sr, sc] = START_RGB
    bg = np.repeat(np.repeat(colors, cell, axis=0), cell, axis=1)
    pad = max(cell // 5, 1)
    scale = max(cell // 16, 1)
    tiles = np.empty((len(ep.item_cells), 2, cell, cell, 3), np.uint8)
    for i, (flat, t) in enumerate(zip(ep.item_cells, ep.item_types, strict=True)):
        t = int(t)
        r, c = divmod(int(flat), board.cols)
        rgb = TYPE_COLORS[t]
        tiles[i] = colors[r, c]
        tiles[i, 0, pad : cell - pad, pad : cell - pad] = rgb
        if cell < 4:
            tiles[i, 1] = tiles[i, 0]
            continue
        tiles[i, 1, 1 : cell - 1, 1 : cell - 1] = rgb
        if values and cell >= 12:
            mask = text_mask(value_label(float(ep.hidden_values[t])), scale)[:, : cell - 2]
            ys, xs = np.nonzero(mask)
            y0, x0 = (cell - mask.shape[0]) // 2, (cell - mask.shape[1]) // 2
            tiles[i, 1, y0 + ys, x0 + xs] = text_color(rgb)
    inset = max(min(pad + 1, (cell - 1) // 2), 0)
    return bg, tiles, inset


def _item_states(ep: EpisodeLog) -> np.ndarray:
    """(steps + 1, items) int8: per frame, each item absent (-1), on the board (0), or on the
    board with its value known (1)."""
    present = items_present(ep)
    rows = np.arange(len(present))[:, None]
    known = known_from(ep, len(TYPE_COLORS))[np.asarray(ep.item_types, np.int64)][None]
    return np.where(present, (rows >= known).astype(np.int8), np.int8(-1))


def board_frames(
    layout: Layout,
    ep: EpisodeLog,
    cell: int = IMAGE_CELL,
    buffer: np.ndarray | None = None,
    values: bool = True,
) -> np.ndarray:
    """(steps + 1, rows * cell, cols * cell, 3) uint8: the board before each step, then after.

    The colours of :func:`benchmark.envs.render.render_rgb`, drawn from the log: an item is a square
    inset by ``cell // 5`` pixels, the agent one inset by a pixel more (but at least a pixel wide,
    so that it shows in small frames too). Once its type's value is known (from the frame after
    the reveal on) an item fills its cell but a pixel, and with ``values`` and cells of at least
    12 pixels the value is written on it (:func:`value_label`, in black or white). With
    ``buffer`` (large enough, of the frames' shape past its first axis) the frames are drawn into
    it, and a view of it is returned. :func:`iter_board_frames` gives the same frames one by one.
    """
    bg, tiles, inset = _board_parts(layout, ep, cell, values)
    states = _item_states(ep)
    n = len(states)
    if buffer is None or len(buffer) < n or buffer.shape[1:] != bg.shape:
        frames = np.empty((n, *bg.shape), np.uint8)
    else:
        frames = buffer[:n]
    frames[:] = bg
    cols = layout.board.cols
    for i, flat in enumerate(ep.item_cells):
        ir, ic = divmod(int(flat), cols)
        for state in (0, 1):
            frames[
                states[:, i] == state, ir * cell : (ir + 1) * cell, ic * cell : (ic + 1) * cell
            ] = tiles[i, state]
    size = cell - 2 * inset
    r, c = np.divmod(agent_cells(ep), cols)
    span = np.arange(size)
    ys = (r * cell + inset)[:, None, None] + span[None, :, None]
    xs = (c * cell + inset)[:, None, None] + span[None, None, :]
    frames[np.arange(n)[:, None, None], ys, xs] = AGENT_RGB
    return frames


def iter_board_frames(
    layout: Layout, ep: EpisodeLog, cell: int = IMAGE_CELL, values: bool = True
) -> Iterator[np.ndarray]:
    """The frames of :func:`board_frames`, one at a time, drawn incrementally: each redraws only
    the cells that changed (the agent's old and new cell, items picked up, put back or
    revealed). The same array is yielded every time, changed in place: copy it to keep it."""
    bg, tiles, inset = _board_parts(layout, ep, cell, values)
    states = _item_states(ep)
    agent = agent_cells(ep)
    cols = layout.board.cols
    item_at = {int(flat): i for i, flat in enumerate(ep.item_cells)}
    frame = bg.copy()

    def draw(flat: int, k: int) -> None:
        r, c = divmod(flat, cols)
        view = frame[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
        i = item_at.get(flat)
        if i is None or states[k, i] < 0:
            view[:] = bg[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
        else:
            view[:] = tiles[i, states[k, i]]
        if flat == agent[k]:
            view[inset : cell - inset, inset : cell - inset] = AGENT_RGB

    for flat in item_at:
        draw(flat, 0)
    draw(int(agent[0]), 0)
    yield frame
    for k in range(1, len(states)):
        dirty = {int(agent[k - 1]), int(agent[k])}
        changed = np.flatnonzero(states[k] != states[k - 1])
        dirty.update(int(ep.item_cells[i]) for i in changed.tolist())
        for flat in dirty:
            draw(flat, k)
        yield frame


def events(ep: EpisodeLog) -> list[dict[str, Any]]:
    """The reveals and recalls of an episode, in step order."""
    out: list[dict[str, Any]] = []
    for k, (a, p, rv) in enumerate(zip(ep.actions, ep.picked, ep.revealed, strict=True)):
        if a == RECALL:
            out.append({"step": k, "kind": "recall", "item": -1, "item_type": -1, "value": 0.0})
        elif rv and p >= 0:
            t = int(ep.item_types[p])
            out.append(
                {
                    "step": k,
                    "kind": "reveal",
                    "item": int(p),
                    "item_type": t,
                    "value": float(ep.hidden_values[t]),
                }
            )
    return out


def event_text(e: dict[str, Any]) -> str:
    """A one-line description of an event."""
    if e["kind"] == "recall":
        return f"step {e['step']}: recall"
    return (
        f"step {e['step']}: revealed {ITEM_TYPES[e['item_type']]} = {e['value']:g} "
        f"(item {e['item']})"
    )
