"""Episode recordings: one ``.mcap`` and one ``.rrd`` per run, written as the episodes finish.

:class:`RunRecorder` takes the :class:`~benchmark.episode.EpisodeLog` of each played episode and
appends it to ``<run_name>.mcap.part`` (one finished, flushed chunk per episode, so a killed run
leaves every finished episode readable) and ``<run_name>.rrd.part``; ``close()`` publishes
``<run_name>.mcap`` and ``<run_name>.rrd`` by atomic rename, ``abort()`` (or an exception out of
``with RunRecorder(...)``) finishes the files under their ``.part`` names. :func:`read_mcap`
reads every complete episode back, exactly, from a finished, truncated or ``.part`` file;
:func:`rescore` recomputes the run's summary with :func:`benchmark.metrics.summarize`.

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
  :mod:`benchmark.render`, plus the final state.
- ``/recallgrid/log`` — ``foxglove.Log``: episode starts and ends, reveals and recalls.

Rerun
-----
``.rrd`` (rerun-sdk pinned: its version is the recording property ``recallgrid`` and the
document ``run``): per episode ``k`` the entity tree ``episode/<k>`` on the ``step`` timeline:
``board`` (segmentation image: floor, wall, start; see the root ``AnnotationContext``),
``items`` and ``agent`` (points, class ids of the same context), ``trail`` (line strips of the
path so far, broken at recalls), ``scalars/{subgoal,inventory,reward,return}``, ``events``
(text log of reveals and recalls) and ``info`` (a document: meta, hidden values, record). The
default blueprint shows the first episodes as tabs. Each entity of an episode is one
``send_columns`` call (one chunk).

Cost
----
About 2.5 ms of CPU per greedy episode on the 2-core CI machine (MCAP ~1.1, RRD ~1.4), on the
scorer's process, while the workers play; ``python scripts/bench_recording.py`` measures it.
"""

from __future__ import annotations

import io
import json
import math
import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import ITEM_TYPES, NUM_TYPES, SUBGOAL_NONE
from benchmark.episode import EpisodeLog
from benchmark.layouts import Layout, format_layout, parse_layout
from benchmark.metrics import summarize
from benchmark.render import AGENT_RGB, FLOOR_RGB, START_RGB, TYPE_COLORS, WALL_RGB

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


def _dumps(x: Any) -> str:
    # repr-exact floats (json uses float.__repr__); NaN stays readable by json.loads.
    return json.dumps(x, separators=(",", ":"))


def _json_lines(doc: dict[str, Any]) -> str:
    """A JSON object with one member per line (members compact: json's C encoder, no indent)."""
    return "{\n" + ",\n".join(f"  {_dumps(k)}: {_dumps(v)}" for k, v in doc.items()) + "\n}"


def _num(x: Any) -> str:
    """A float as JSON, exactly (``repr``); non-finite values as ``json`` writes them."""
    x = float(x)
    return repr(x) if math.isfinite(x) else json.dumps(x)


def _array_json(v: np.ndarray) -> str:
    """An array as nested JSON lists (``str`` of the list is JSON, and fast, for these dtypes)."""
    if v.dtype.kind in "iu" or (v.dtype.kind == "f" and np.isfinite(v).all()):
        return str(v.tolist())
    return _dumps(np.asarray(v).tolist())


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
                    text = cache[key] = f'"{k}":{_array_json(v)}'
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

    The colours of :func:`benchmark.render.render_rgb`, drawn from the log: an item is a square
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


class _McapWriter:
    """The MCAP half of a run: JSON channels plus foxglove.RawImage / foxglove.Log."""

    def __init__(self, path: Path, header: dict[str, Any], layout: Layout, cell: int) -> None:
        import foxglove
        from foxglove.channels import LogChannel, RawImageChannel
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._layout, self._cell = layout, cell
        board = layout.board
        self._frames = np.empty((0, board.rows * cell, board.cols * cell, 3), np.uint8)
        self._texts: dict[tuple[Any, ...], str] = {}  # observations_json's cache
        # foxglove-sdk's (Rust) writer holds every channel: our JSON ones and its well-known
        # ones. Chunks are finished by flush() at each episode end; the size bounds long ones.
        self._ctx = foxglove.Context()
        self._w = foxglove.open_mcap(
            path,
            allow_overwrite=True,
            context=self._ctx,
            writer_options=MCAPWriteOptions(
                compression=MCAPCompression.Zstd, chunk_size=8 << 20, compression_threads=0
            ),
        )
        self._ch: dict[str, Any] = {}
        for topic, name, schema, meta in JSON_CHANNELS:
            ch = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=name, encoding="jsonschema", data=_dumps(schema).encode()
                ),
                message_encoding="json",
                context=self._ctx,
                metadata=meta,
            )
            self._ch[topic] = ch.base
        self._grid = RawImageChannel(TOPIC_GRID, context=self._ctx)
        self._logs = LogChannel(TOPIC_LOG, context=self._ctx)
        self._w.write_metadata(
            "recallgrid.run",
            {k: v if isinstance(v, str) else _dumps(v) for k, v in header.items()},
        )
        self._t = 0
        self._put(TOPIC_RUN, self._t, _dumps(header).encode())
        self._w.flush()

    def _put(self, topic: str, t: int, data: bytes) -> None:
        self._ch[topic].log(data, log_time=t)

    def _log(self, t: int, text: str, warn: bool = False) -> None:
        from foxglove.messages import Log, LogLevel, Timestamp

        sec, nsec = divmod(t, 1_000_000_000)
        msg = Log(
            timestamp=Timestamp(sec=sec, nsec=nsec),
            level=LogLevel.Warning if warn else LogLevel.Info,
            message=text,
            name="recallgrid",
        )
        self._logs.log(msg, log_time=t)

    def add(self, index: int, ep: EpisodeLog) -> None:
        from foxglove.messages import RawImage, Timestamp

        t0 = self._t
        n = len(ep.actions)
        obs = ep.observations
        spec = {k: [v.dtype.str, list(v.shape)] for k, v in obs[0].items()} if obs else {}
        head = {
            "episode": index,
            "meta": ep.meta,
            "start_cell": int(ep.start_cell),
            "item_cells": [int(c) for c in ep.item_cells],
            "item_types": [int(c) for c in ep.item_types],
            "optimal_length": int(ep.optimal_length),
            "observation_spec": spec,
        }
        self._put(TOPIC_EPISODE, t0, _dumps(head).encode())
        self._log(t0, f"episode {index} start: {_dumps(ep.meta)}")

        obs_text = observations_json(obs, self._texts)

        self._put(
            TOPIC_HIDDEN,
            t0,
            _dumps({"episode": index, "values": [float(v) for v in ep.hidden_values]}).encode(),
        )
        put = self._ch[TOPIC_STEP].log
        for k, (a, r, g, p, rv, inv, pos) in enumerate(
            zip(
                ep.actions,
                ep.rewards,
                ep.subgoals,
                ep.picked,
                ep.revealed,
                ep.inventory,
                ep.positions,
                strict=True,
            )
        ):
            t = t0 + k * STEP_NS
            s = (
                f'{{"episode":{index},"step":{k},"action":{int(a)},"reward":{_num(r)},'
                f'"subgoal":{int(g)},"picked":{int(p)},"revealed":{"true" if rv else "false"},'
                f'"inventory":{_num(inv)},"position":{int(pos)}'
            )
            s = f'{s},"observation":{obs_text[k]}}}' if k < len(obs) else s + "}"
            put(s.encode(), log_time=t)
        for e in events(ep):
            t = t0 + (e["step"] + 1) * STEP_NS
            self._put(TOPIC_EVENT, t, _dumps({"episode": index, **e}).encode())
            self._log(t, f"episode {index} {event_text(e)}", warn=e["kind"] == "recall")

        if len(self._frames) < n + 1:  # one buffer for every episode's frames
            self._frames = np.empty((2 * (n + 1), *self._frames.shape[1:]), np.uint8)
        frames = board_frames(self._layout, ep, self._cell, self._frames)
        _, h, w, _ = frames.shape
        for k in range(len(frames)):
            t = t0 + k * STEP_NS
            sec, nsec = divmod(t, 1_000_000_000)
            img = RawImage(
                timestamp=Timestamp(sec=sec, nsec=nsec),
                frame_id="grid",
                width=w,
                height=h,
                encoding="rgb8",
                step=w * 3,
                data=frames[k].tobytes(),
            )
            self._grid.log(img, log_time=t)

        t_end = t0 + n * STEP_NS
        end = {
            "episode": index,
            "success": bool(ep.success),
            "status": ep.status,
            "message": ep.message,
            "record": ep.record(),
        }
        finals = ",".join(obs_text[n:])
        s = f'{_dumps(end)[:-1]},"final_observations":[{finals}]}}'
        self._put(TOPIC_EPISODE_END, t_end, s.encode())
        self._log(
            t_end,
            f"episode {index} end: {'success' if ep.success else 'failure'}, {n} steps, "
            f"status {ep.status}",
        )
        self._t = t_end + 2 * STEP_NS
        self._w.flush()  # every message of this episode is now in a finished chunk on disk

    def close(self) -> None:
        self._w.close()


class _Steps:
    """A ``step`` index column (rerun's ``TimeColumnLike`` protocol), from int64 numpy."""

    __slots__ = ("array",)

    def __init__(self, steps: Any) -> None:
        import pyarrow as pa

        self.array = pa.array(np.asarray(steps, np.int64))

    def timeline_name(self) -> str:
        return "step"

    def as_arrow_array(self) -> Any:
        return self.array


class _Arrow:
    """A ready arrow array as a rerun component batch (the ``as_arrow_array`` protocol)."""

    __slots__ = ("array",)

    def __init__(self, array: Any) -> None:
        self.array = array

    def as_arrow_array(self) -> Any:
        return self.array


def _fields(batches: Any, columns: bool) -> dict[str, tuple[Any, Any, Any]]:
    """field -> (descriptor, arrow type of one instance, arrow array) of rerun's own batches
    (``columns``: of an archetype's ``columns()``, whose arrays hold one list per row)."""
    out = {}
    for b in batches:
        d = b.component_descriptor()
        a = b.as_arrow_array()
        out[d.component.split(":")[-1]] = (d, a.type.value_type if columns else a.type, a)
    return out


def _vec2(xy: np.ndarray, fsl_type: Any) -> Any:
    """(N, 2) coordinates as a rerun fixed-size-list (Position2D, Vec2D) arrow array."""
    import pyarrow as pa

    flat = pa.array(np.ascontiguousarray(xy, np.float32).reshape(-1), fsl_type.value_type)
    return pa.FixedSizeListArray.from_arrays(flat, type=fsl_type)


def _unit_offsets(n: int) -> np.ndarray:
    return np.arange(n + 1, dtype=np.int32)


def _offsets(lengths: np.ndarray) -> np.ndarray:
    out = np.zeros(len(lengths) + 1, np.int32)
    np.cumsum(lengths, out=out[1:])
    return out


class _RrdWriter:
    """The Rerun half of a run: one entity tree per episode on the ``step`` timeline.

    Each entity of an episode goes out as one ``send_columns`` call. Its arrow arrays are built
    directly with the descriptors and types that rerun's own archetypes give (taken once, in
    ``__init__``, from ``rr.Points2D.columns(...)`` and the like), which is what makes a run's
    ``.rrd`` cheap: the archetype wrappers cost more per call than the data.
    """

    def __init__(self, path: Path, header: dict[str, Any], layout: Layout) -> None:
        import pyarrow as pa
        import rerun as rr

        self._rr, self._pa, self._layout = rr, pa, layout
        self._rec = rr.RecordingStream("recallgrid", recording_id=header["run_name"])
        self._rec.save(path)
        self._rec.send_recording_name(header["run_name"])
        self._rec.send_property(
            "recallgrid",
            rr.AnyValues(
                rerun_version=rr.__version__,
                run_name=header["run_name"],
                run_meta=_dumps(header["run_meta"]),
                versions=_dumps(header["versions"]),
            ),
        )
        self._rec.log(
            "run",
            rr.TextDocument(
                "```json\n" + json.dumps(header, indent=2) + "\n```",
                media_type=rr.MediaType.MARKDOWN,
            ),
            static=True,
        )
        classes = [
            (CLASS_FLOOR, "floor", tuple(int(x) for x in FLOOR_RGB)),
            (CLASS_WALL, "wall", tuple(int(x) for x in WALL_RGB)),
            (CLASS_START, "start", tuple(int(x) for x in START_RGB)),
            (CLASS_AGENT, "agent", tuple(int(x) for x in AGENT_RGB)),
        ] + [
            (CLASS_ITEM0 + t, ITEM_TYPES[t], tuple(int(x) for x in TYPE_COLORS[t]))
            for t in range(NUM_TYPES)
        ]
        self._rec.log(
            "/",
            rr.AnnotationContext(
                [rr.AnnotationInfo(id=i, label=label, color=c) for i, label, c in classes]
            ),
            static=True,
        )
        board = layout.board
        self._walls = np.where(board.walls, CLASS_WALL, CLASS_FLOOR).astype(np.uint8)
        self._image = _fields(rr.SegmentationImage(self._walls).as_component_batches(), False)
        self._doc = _fields(
            rr.TextDocument("", media_type=rr.MediaType.MARKDOWN).as_component_batches(), False
        )
        self._points = _fields(
            rr.Points2D.columns(positions=[[0.0, 0.0]], class_ids=[0], radii=[0.0]), True
        )
        self._strips = _fields(rr.LineStrips2D.columns(strips=[[[0.0, 0.0], [1.0, 1.0]]]), True)
        self._scalars = _fields(rr.Scalars.columns(scalars=[0.0]), True)
        self._textlog = _fields(rr.TextLog.columns(text=["x"], level=["INFO"]), True)
        self._dtypes: dict[Any, np.dtype] = {}  # arrow type -> numpy dtype of _array's fast path
        self._episodes = 0

    def _column(self, fields: dict[str, Any], name: str, values: Any, offsets: np.ndarray) -> Any:
        return self._rr.ComponentColumn(fields[name][0], _Arrow(values), offsets=offsets)

    def _array(self, fields: dict[str, Any], name: str, values: Any) -> Any:
        vt = fields[name][1]
        if isinstance(values, np.ndarray):  # numpy of the exact dtype: pyarrow's fast path
            dtype = self._dtypes.get(vt)
            if dtype is None:
                dtype = self._dtypes[vt] = np.dtype(vt.to_pandas_dtype())
            return self._pa.array(values.astype(dtype, copy=False))
        return self._pa.array(values, type=vt)

    def _vec2(self, fields: dict[str, Any], name: str, xy: np.ndarray) -> Any:
        return _vec2(xy, fields[name][1])

    def _strips_array(self, xy: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> Any:
        """The strips ``xy[starts[i]:ends[i]]`` as one LineStrip2D arrow array."""
        pa, vt = self._pa, self._strips["strips"][1]
        lengths = ends - starts
        offsets = _offsets(lengths)
        idx = np.arange(offsets[-1]) - np.repeat(offsets[:-1] - starts, lengths)
        return pa.ListArray.from_arrays(offsets, _vec2(xy[idx], vt.value_type), type=vt)

    def columns(self, index: int, ep: EpisodeLog) -> list[tuple[str, list[int], list[Any]]]:
        """(entity, step of each row, component columns) of every entity of one episode."""
        board = self._layout.board
        root = f"episode/{index}"
        n = len(ep.actions)
        actions = np.asarray(ep.actions, np.int64)
        picked = np.asarray(ep.picked, np.int64)
        steps = np.arange(n + 1)
        one = _unit_offsets(1)
        out: list[tuple[str, Any, list[Any]]] = []

        seg = self._walls.copy()
        sr, sc = divmod(int(ep.start_cell), board.cols)
        seg[sr, sc] = CLASS_START
        f = self._image
        buffer = self._pa.ListArray.from_arrays(
            np.array([0, seg.size], np.int32), self._pa.array(seg.reshape(-1)), type=f["buffer"][1]
        )
        out.append(
            (
                f"{root}/board",
                [0],
                [
                    self._column(f, "buffer", buffer, one),
                    self._column(f, "format", f["format"][2], one),
                ],
            )
        )
        info = {"meta": ep.meta, "hidden_values": list(ep.hidden_values), "record": ep.record()}
        text = "```json\n" + _json_lines(info) + "\n```"
        f = self._doc
        out.append(
            (
                f"{root}/info",
                [0],
                [
                    self._column(f, "text", self._array(f, "text", [text]), one),
                    self._column(f, "media_type", f["media_type"][2], one),
                ],
            )
        )

        # The agent's cell before each step and after the last one.
        cells = agent_cells(ep)
        xy = np.stack([cells % board.cols, cells // board.cols], axis=1) + 0.5
        f, unit = self._points, _unit_offsets(n + 1)
        out.append(
            (
                f"{root}/agent",
                steps,
                [
                    self._column(f, "positions", self._vec2(f, "positions", xy), unit),
                    self._column(
                        f, "radii", self._array(f, "radii", np.full(n + 1, 0.4, np.float32)), unit
                    ),
                    self._column(
                        f,
                        "class_ids",
                        self._array(f, "class_ids", np.full(n + 1, CLASS_AGENT)),
                        unit,
                    ),
                ],
            )
        )

        # Items: only when the set on the board changes (start, pickups, recalls).
        n_items = len(ep.item_cells)
        if n_items:
            change = np.concatenate([[0], np.flatnonzero((actions == RECALL) | (picked >= 0)) + 1])
            masks = items_present(ep)[change]
            icells = np.asarray(ep.item_cells, np.int64)
            ixy = np.stack([icells % board.cols, icells // board.cols], axis=1) + 0.5
            iclass = CLASS_ITEM0 + np.asarray(ep.item_types, np.int64)
            rows, which = np.nonzero(masks)
            counts = masks.sum(axis=1)
            offs = _offsets(counts)
            out.append(
                (
                    f"{root}/items",
                    change,
                    [
                        self._column(f, "positions", self._vec2(f, "positions", ixy[which]), offs),
                        self._column(
                            f,
                            "radii",
                            self._array(f, "radii", np.full(len(which), 0.35, np.float32)),
                            offs,
                        ),
                        self._column(
                            f, "class_ids", self._array(f, "class_ids", iclass[which]), offs
                        ),
                    ],
                )
            )

        # Trail: the path so far as strips, a new strip after each recall.
        cuts = np.concatenate([[0], np.flatnonzero(actions == RECALL) + 1])
        per_row = np.searchsorted(cuts, steps, side="right")  # strips of row k: cuts[:j]
        row_of = np.repeat(steps, per_row)
        s = np.arange(int(per_row.sum())) - np.repeat(_offsets(per_row)[:-1], per_row)
        starts = cuts[s]
        last = s == per_row[row_of] - 1
        ends = np.where(last, row_of + 1, cuts[np.minimum(s + 1, len(cuts) - 1)])
        out.append(
            (
                f"{root}/trail",
                steps,
                [
                    self._column(
                        self._strips,
                        "strips",
                        self._strips_array(xy, starts, ends),
                        _offsets(per_row),
                    )
                ],
            )
        )

        if n:
            rewards = np.asarray(ep.rewards, np.float64)
            subgoals = np.asarray(ep.subgoals, np.float64)
            f, unit = self._scalars, _unit_offsets(n)
            for name, values, idx in (
                ("subgoal", np.where(subgoals == SUBGOAL_NONE, np.nan, subgoals), steps[:-1]),
                ("inventory", np.asarray(ep.inventory, np.float64), steps[1:]),
                ("reward", rewards, steps[1:]),
                ("return", np.cumsum(rewards), steps[1:]),
            ):
                out.append(
                    (
                        f"{root}/scalars/{name}",
                        idx,
                        [self._column(f, "scalars", self._array(f, "scalars", values), unit)],
                    )
                )
        evs = events(ep)
        if evs:
            f, unit = self._textlog, _unit_offsets(len(evs))
            texts = [event_text(e) for e in evs]
            level = ["INFO" if e["kind"] == "reveal" else "WARN" for e in evs]
            out.append(
                (
                    f"{root}/events",
                    [e["step"] + 1 for e in evs],
                    [
                        self._column(f, "text", self._array(f, "text", texts), unit),
                        self._column(f, "level", self._array(f, "level", level), unit),
                    ],
                )
            )
        return out

    def add(self, index: int, ep: EpisodeLog) -> None:
        for entity, times, cols in self.columns(index, ep):
            self._rec.send_columns(entity, indexes=[_Steps(times)], columns=cols)
        self._episodes += 1

    def blueprint(self) -> Any:
        import rerun.blueprint as rrb

        tabs = []
        for k in range(min(self._episodes, BLUEPRINT_TABS)):
            root = f"episode/{k}"
            tabs.append(
                rrb.Horizontal(
                    rrb.Spatial2DView(
                        origin=root,
                        contents=[
                            f"{root}/board",
                            f"{root}/items",
                            f"{root}/agent",
                            f"{root}/trail",
                        ],
                        name=f"episode {k}",
                    ),
                    rrb.Vertical(
                        rrb.TimeSeriesView(
                            origin=f"{root}/scalars", name="subgoal, inventory, reward"
                        ),
                        rrb.TextLogView(origin=f"{root}/events", name="reveals and recalls"),
                        rrb.TextDocumentView(origin=f"{root}/info", name="episode"),
                        row_shares=[3, 2, 2],
                    ),
                    column_shares=[3, 2],
                    name=f"episode {k}",
                )
            )
        if not tabs:
            return rrb.Blueprint(rrb.TextDocumentView(origin="run", name="run"))
        return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=False)

    def close(self) -> None:
        self._rec.send_blueprint(self.blueprint(), make_active=True, make_default=True)
        self._rec.flush()
        self._rec.disconnect()


class RunRecorder:
    """Writes the episodes of one run to ``<out_dir>/<run_name>.mcap`` and ``.rrd`` as they end."""

    def __init__(
        self,
        out_dir: Path,
        run_name: str,
        run_meta: dict[str, Any],
        mcap: bool = True,
        rrd: bool = True,
        *,
        layout: Layout,
        image_cell: int = IMAGE_CELL,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.run_name = run_name
        self.mcap_path = self.out_dir / f"{run_name}.mcap"
        self.rrd_path = self.out_dir / f"{run_name}.rrd"
        header = {
            "run_name": run_name,
            "run_meta": run_meta,
            "layout": format_layout(layout),
            "versions": versions(),
        }
        self._mcap = (
            _McapWriter(_part(self.mcap_path), header, layout, image_cell) if mcap else None
        )
        self._rrd = _RrdWriter(_part(self.rrd_path), header, layout) if rrd else None
        self.episodes = 0
        self._closed = False

    def add_episode(self, ep: EpisodeLog) -> None:
        """Append one finished episode; in the ``.mcap.part`` it is on disk when this returns."""
        if self._closed:
            raise RuntimeError("the recorder is closed")
        if self._mcap is not None:
            self._mcap.add(self.episodes, ep)
        if self._rrd is not None:
            self._rrd.add(self.episodes, ep)
        self.episodes += 1

    def close(self) -> None:
        """Finish both files and publish them under their final names (atomic rename)."""
        if self._closed:
            return
        self._finish()
        if self._mcap is not None:
            os.replace(_part(self.mcap_path), self.mcap_path)
        if self._rrd is not None:
            os.replace(_part(self.rrd_path), self.rrd_path)

    def abort(self) -> None:
        """Finish both files but keep their ``.part`` names: the run did not complete (it can be
        resumed from them, see :mod:`benchmark.scoring`)."""
        if not self._closed:
            self._finish()

    def _finish(self) -> None:
        self._closed = True
        if self._mcap is not None:
            self._mcap.close()
        if self._rrd is not None:
            self._rrd.close()

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _part(path: Path) -> Path:
    return path.with_name(path.name + ".part")


# ---------------------------------------------------------------------------------------------
# Reading


class JsonDecoderFactory:
    """An ``mcap`` decoder factory for our ``json`` channels: message bytes -> ``json.loads``."""

    def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return json.loads


def decoder_factories() -> list[Any]:
    """Decoder factories for every channel of our files (JSON and foxglove protobuf).

    ``mcap.reader.make_reader(f, decoder_factories=decoder_factories()).iter_decoded_messages()``
    """
    from mcap.decoder import DecoderFactory
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

    json_factory = type("RecallGridJsonDecoderFactory", (JsonDecoderFactory, DecoderFactory), {})
    return [json_factory(), ProtobufDecoderFactory()]


def _observation(d: dict[str, Any], spec: dict[str, Any]) -> dict[str, np.ndarray]:
    out = {}
    for k, v in d.items():
        if k in spec:
            dtype, shape = spec[k]
            out[k] = np.asarray(v, dtype=np.dtype(dtype)).reshape(shape)
        else:
            out[k] = np.asarray(v)
    return out


def _iter_records(data: bytes) -> tuple[list[Any], bool]:
    """The records of an MCAP file up to the first damage, and whether the file is complete."""
    from mcap.records import Footer
    from mcap.stream_reader import StreamReader

    out: list[Any] = []
    reader = StreamReader(io.BytesIO(data), validate_crcs=True)
    try:
        out.extend(reader.records)  # ends after the footer and the closing magic
    except Exception:  # truncated or damaged: keep what came before
        return out, False
    return out, any(isinstance(r, Footer) for r in out[-3:])


def read_mcap(
    path: str | Path, observations: bool = True
) -> tuple[dict[str, Any], list[EpisodeLog], bool]:
    """(run_meta, every complete episode, truncated) of a recording, finished or not.

    A truncated or ``.part`` file gives the episodes whose last message is on disk, and
    ``truncated=True``; it never raises for a short file. ``observations=False`` skips
    rebuilding the observation arrays (faster, for re-scoring).
    """
    from mcap.records import Channel, Message

    records, complete = _iter_records(Path(path).read_bytes())
    topics: dict[int, str] = {}
    run_meta: dict[str, Any] = {}
    heads: dict[int, dict[str, Any]] = {}
    logs: dict[int, EpisodeLog] = {}
    done: list[EpisodeLog] = []
    for r in records:
        if isinstance(r, Channel):
            topics[r.id] = r.topic
            continue
        if not isinstance(r, Message):
            continue
        topic = topics.get(r.channel_id)
        if topic == TOPIC_STEP:
            m = json.loads(r.data)
            ep = logs.get(m["episode"])
            if ep is None:
                continue
            ep.actions.append(m["action"])
            ep.rewards.append(m["reward"])
            ep.subgoals.append(m["subgoal"])
            ep.picked.append(m["picked"])
            ep.revealed.append(m["revealed"])
            ep.inventory.append(m["inventory"])
            ep.positions.append(m["position"])
            if observations and "observation" in m:
                spec = heads[m["episode"]]["observation_spec"]
                ep.observations.append(_observation(m["observation"], spec))
        elif topic == TOPIC_EPISODE:
            m = json.loads(r.data)
            heads[m["episode"]] = m
            logs[m["episode"]] = EpisodeLog(
                meta=m["meta"],
                start_cell=m["start_cell"],
                item_cells=m["item_cells"],
                item_types=m["item_types"],
                hidden_values=[],
                optimal_length=m["optimal_length"],
            )
        elif topic == TOPIC_HIDDEN:
            m = json.loads(r.data)
            ep = logs.get(m["episode"])
            if ep is not None and not ep.hidden_values:
                ep.hidden_values = m["values"]
        elif topic == TOPIC_EPISODE_END:
            m = json.loads(r.data)
            ep = logs.pop(m["episode"], None)
            if ep is None:
                continue
            ep.success, ep.status, ep.message = m["success"], m["status"], m["message"]
            if observations:
                spec = heads[m["episode"]]["observation_spec"]
                ep.observations.extend(_observation(o, spec) for o in m["final_observations"])
            done.append(ep)
        elif topic == TOPIC_RUN:
            run_meta = json.loads(r.data)["run_meta"]
    return run_meta, done, not complete or bool(logs)


def read_header(path: str | Path) -> dict[str, Any]:
    """The ``/recallgrid/run`` message of a recording: run name, meta, layout text, versions."""
    from mcap.records import Channel, Message

    records, _ = _iter_records(Path(path).read_bytes())
    topics: dict[int, str] = {}
    for r in records:
        if isinstance(r, Channel):
            topics[r.id] = r.topic
        elif isinstance(r, Message) and topics.get(r.channel_id) == TOPIC_RUN:
            return json.loads(r.data)
    raise ValueError(f"{path}: no {TOPIC_RUN} message (not a RecallGrid recording?)")


def read_layout(path: str | Path) -> Layout:
    """The layout a recording was played on."""
    return parse_layout(read_header(path)["layout"], source=f"{path}:{TOPIC_RUN}")


def rescore(path: str | Path) -> dict[str, Any]:
    """The run's summary recomputed from the recording; equals the live scorer's."""
    _, episodes, _ = read_mcap(path, observations=False)
    return summarize([ep.record() for ep in episodes])


__all__ = [
    "JSON_CHANNELS",
    "STEP_NS",
    "JsonDecoderFactory",
    "RunRecorder",
    "board_frames",
    "decoder_factories",
    "events",
    "read_header",
    "read_layout",
    "read_mcap",
    "rescore",
    "versions",
]
