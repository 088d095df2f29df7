"""Reading recordings back: every complete episode of a finished, truncated or ``.part`` MCAP file,
exactly, and the decoders a plain ``mcap`` reader needs for its channels.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.maps.layouts import Layout, parse_layout
from benchmark.recording.episode import EpisodeLog
from benchmark.recording.schema import (
    TOPIC_EPISODE,
    TOPIC_EPISODE_END,
    TOPIC_HIDDEN,
    TOPIC_RUN,
    TOPIC_STEP,
)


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
