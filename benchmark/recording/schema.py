"""What a recording holds: its topics, JSON schemas and step messages, and the board frames.

MCAP topics
-----------
Log times are synthetic: ``STEP_NS`` per step, episodes one after another. Step ``k`` of an
episode is at ``t0 + k * STEP_NS``: the state the agent saw before its ``k``-th action.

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

- ``/recallgrid/grid`` — ``foxglove.RawImage`` (``rgb8``): the board at each step, colours of
  :mod:`benchmark.envs.render`, plus the final state.
- ``/recallgrid/log`` — ``foxglove.Log``: episode starts and ends, reveals and recalls.

The files themselves are written by :mod:`benchmark.recording.mcap_writer` and
:mod:`benchmark.recording.rrd_writer` and read back by :mod:`benchmark.recording.reader`.
"""

from __future__ import annotations

import json
import math
import platform
from typing import Any

import numpy as np

from benchmark.constants import ITEM_TYPES
from benchmark.envs.render import AGENT_RGB, FLOOR_RGB, START_RGB, TYPE_COLORS, WALL_RGB
from benchmark.maps.layouts import Layout
from benchmark.recording.episode import EpisodeLog

STEP_NS = 100_000_000  # synthetic log time of one step: 10 steps a second in players
RECALL = 4
IMAGE_CELL = 4  # pixels per cell of the /recallgrid/grid frames
BLUEPRINT_TABS = 8  # episodes given a tab in the default Rerun blueprint

TOPIC_RUN = "/recallgrid/run"
TOPIC_EPISODE = "/recallgrid/episode"
TOPIC_STEP = "/recallgrid/step"
TOPIC_HIDDEN = "/recallgrid/hidden"
TOPIC_EVENT = "/recallgrid/event"
TOPIC_EPISODE_END = "/recallgrid/episode_end"
TOPIC_GRID = "/recallgrid/grid"
TOPIC_LOG = "/recallgrid/log"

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


def board_frames(
    layout: Layout, ep: EpisodeLog, cell: int = IMAGE_CELL, buffer: np.ndarray | None = None
) -> np.ndarray:
    """(steps + 1, rows * cell, cols * cell, 3) uint8: the board before each step, then after.

    The colours of :func:`benchmark.envs.render.render_rgb`, drawn from the log: an item is a square
    inset by ``cell // 5`` pixels, the agent one inset by a pixel more (but at least a pixel wide,
    so that it shows in small frames too). With ``buffer`` (large enough, of the frames' shape
    past its first axis) the frames are drawn into it, and a view of it is returned.
    """
    board = layout.board
    tiles = np.where(board.walls[..., None], WALL_RGB, FLOOR_RGB).astype(np.uint8)
    sr, sc = divmod(int(ep.start_cell), board.cols)
    tiles[sr, sc] = START_RGB
    bg = np.repeat(np.repeat(tiles, cell, axis=0), cell, axis=1)
    present = items_present(ep)
    if buffer is None or len(buffer) < len(present) or buffer.shape[1:] != bg.shape:
        frames = np.empty((len(present), *bg.shape), np.uint8)
    else:
        frames = buffer[: len(present)]
    frames[:] = bg
    pad = max(cell // 5, 1)
    for i, (flat, t) in enumerate(zip(ep.item_cells, ep.item_types, strict=True)):
        ir, ic = divmod(int(flat), board.cols)
        frames[
            present[:, i],
            ir * cell + pad : (ir + 1) * cell - pad,
            ic * cell + pad : (ic + 1) * cell - pad,
        ] = TYPE_COLORS[int(t)]
    inset = max(min(pad + 1, (cell - 1) // 2), 0)
    size = cell - 2 * inset
    r, c = np.divmod(agent_cells(ep), board.cols)
    span = np.arange(size)
    ys = (r * cell + inset)[:, None, None] + span[None, :, None]
    xs = (c * cell + inset)[:, None, None] + span[None, None, :]
    frames[np.arange(len(frames))[:, None, None], ys, xs] = AGENT_RGB
    return frames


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
