"""The Rerun half of a recording: one entity tree per episode on the ``step`` timeline.

``.rrd`` (rerun-sdk pinned: its version is the recording property ``recallgrid`` and the
document ``run``): per episode ``k`` the entity tree ``episode/<k>`` on the ``step`` timeline:
``board`` (segmentation image: floor, wall, start; see the root ``AnnotationContext``),
``items`` and ``agent`` (points, class ids of the same context), ``trail`` (line strips of the
path so far, broken at recalls), ``scalars/{subgoal,inventory,reward,return}``, ``events``
(text log of reveals and recalls) and ``info`` (a document: meta, hidden values, record). The
default blueprint shows the first episodes as tabs. Each entity of an episode is one
``send_columns`` call (one chunk).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import ITEM_TYPES, NUM_TYPES, SUBGOAL_NONE
from benchmark.envs.render import AGENT_RGB, FLOOR_RGB, START_RGB, TYPE_COLORS, WALL_RGB
from benchmark.maps.layouts import Layout
from benchmark.recording.episode import EpisodeLog
from benchmark.recording.schema import (
    BLUEPRINT_TABS,
    CLASS_AGENT,
    CLASS_FLOOR,
    CLASS_ITEM0,
    CLASS_START,
    CLASS_WALL,
    RECALL,
    agent_cells,
    dumps,
    event_text,
    events,
    items_present,
    json_lines,
)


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


class RrdWriter:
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
                run_meta=dumps(header["run_meta"]),
                versions=dumps(header["versions"]),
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
        text = "```json\n" + json_lines(info) + "\n```"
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
