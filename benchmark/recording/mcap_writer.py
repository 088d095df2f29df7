"""The MCAP half of a recording: JSON channels beside foxglove.RawImage and foxglove.Log, and the
protobuf ``recallgrid.StepStats`` channel for plots.

The topics and schemas are :mod:`benchmark.recording.schema`'s. Log times start at ``EPOCH_NS``
and follow the episodes one after another, so a run's file depends on its episodes only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from benchmark.maps.layouts import Layout
from benchmark.recording.episode import EpisodeLog
from benchmark.recording.schema import (
    EPISODE_GAP_STEPS,
    EPOCH_NS,
    JSON_CHANNELS,
    STEP_NS,
    TOPIC_EPISODE,
    TOPIC_EPISODE_END,
    TOPIC_EVENT,
    TOPIC_GRID,
    TOPIC_HIDDEN,
    TOPIC_LOG,
    TOPIC_RUN,
    TOPIC_STATS,
    TOPIC_STEP,
    dumps,
    event_text,
    events,
    iter_board_frames,
    num_json,
    observations_json,
    stamp,
    stats_descriptor,
    step_stats,
)


class McapWriter:
    """The MCAP half of a run: JSON channels plus foxglove.RawImage / foxglove.Log and the
    protobuf ``/recallgrid/stats``."""

    def __init__(self, path: Path, header: dict[str, Any], layout: Layout, cell: int) -> None:
        import foxglove
        from foxglove.channels import LogChannel, RawImageChannel
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._layout, self._cell = layout, cell
        board = layout.board
        self._shape = (board.rows * cell, board.cols * cell)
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
                    name=name, encoding="jsonschema", data=dumps(schema).encode()
                ),
                message_encoding="json",
                context=self._ctx,
                metadata=meta,
            )
            self._ch[topic] = ch.base
        self._stats = foxglove.Channel(
            TOPIC_STATS,
            schema=foxglove.Schema(
                name="recallgrid.StepStats", encoding="protobuf", data=stats_descriptor()
            ),
            message_encoding="protobuf",
            context=self._ctx,
        ).base
        self._grid = RawImageChannel(TOPIC_GRID, context=self._ctx)
        self._logs = LogChannel(TOPIC_LOG, context=self._ctx)
        self._w.write_metadata(
            "recallgrid.run",
            {k: v if isinstance(v, str) else dumps(v) for k, v in header.items()},
        )
        self._t = EPOCH_NS
        self._put(TOPIC_RUN, self._t, dumps(header).encode())
        self._w.flush()

    def _put(self, topic: str, t: int, data: bytes) -> None:
        self._ch[topic].log(data, log_time=t)

    def _log(self, t: int, text: str, warn: bool = False) -> None:
        from foxglove.messages import Log, LogLevel, Timestamp

        sec, nsec = stamp(t)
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
        self._put(TOPIC_EPISODE, t0, dumps(head).encode())
        self._log(t0, f"episode {index} start: {dumps(ep.meta)}")

        obs_text = observations_json(obs, self._texts)

        self._put(
            TOPIC_HIDDEN,
            t0,
            dumps({"episode": index, "values": [float(v) for v in ep.hidden_values]}).encode(),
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
                f'{{"episode":{index},"step":{k},"action":{int(a)},"reward":{num_json(r)},'
                f'"subgoal":{int(g)},"picked":{int(p)},"revealed":{"true" if rv else "false"},'
                f'"inventory":{num_json(inv)},"position":{int(pos)}'
            )
            s = f'{s},"observation":{obs_text[k]}}}' if k < len(obs) else s + "}"
            put(s.encode(), log_time=t)
        for e in events(ep):
            t = t0 + (e["step"] + 1) * STEP_NS
            self._put(TOPIC_EVENT, t, dumps({"episode": index, **e}).encode())
            self._log(t, f"episode {index} {event_text(e)}", warn=e["kind"] == "recall")

        stats = step_stats(index, ep).tobytes()
        size = len(stats) // (n + 1)
        put = self._stats.log
        for k in range(n + 1):
            put(stats[k * size : (k + 1) * size], log_time=t0 + k * STEP_NS)
        h, w = self._shape
        for k, frame in enumerate(iter_board_frames(self._layout, ep, self._cell)):
            t = t0 + k * STEP_NS
            sec, nsec = stamp(t)
            img = RawImage(
                timestamp=Timestamp(sec=sec, nsec=nsec),
                frame_id="grid",
                width=w,
                height=h,
                encoding="rgb8",
                step=w * 3,
                data=frame.tobytes(),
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
        s = f'{dumps(end)[:-1]},"final_observations":[{finals}]}}'
        self._put(TOPIC_EPISODE_END, t_end, s.encode())
        self._log(
            t_end,
            f"episode {index} end: {'success' if ep.success else 'failure'}, {n} steps, "
            f"status {ep.status}",
        )
        self._t = t_end + EPISODE_GAP_STEPS * STEP_NS
        self._w.flush()  # every message of this episode is now in a finished chunk on disk

    def close(self) -> None:
        self._w.close()
