"""Episode recordings: each scored episode written to MCAP (Foxglove) and Rerun as it finishes,
read back exactly, and looked into.

- :mod:`~benchmark.recording.episode`: :class:`EpisodeLog`, one played episode, and its measures;
- :mod:`~benchmark.recording.schema`: the topics, JSON and protobuf schemas, log times and board
  frames of a recording, and the Foxglove layout (:func:`foxglove_layout`);
- :mod:`~benchmark.recording.mcap_writer`, :mod:`~benchmark.recording.rrd_writer`: the two files;
- :mod:`~benchmark.recording.recorder`: :class:`RunRecorder`, both files of one run, ``.part``
  until published;
- :mod:`~benchmark.recording.reader`: :func:`read_mcap` and the decoders a plain reader needs;
- :mod:`~benchmark.recording.inspect`: tables, terminal replay, trajectory pictures, the viewer.

rerun-sdk, foxglove-sdk and mcap are imported only when a file is written or read.
"""

from __future__ import annotations

from benchmark.recording.episode import EpisodeLog, speed_of_path, subgoal_counts
from benchmark.recording.reader import (
    JsonDecoderFactory,
    decoder_factories,
    read_header,
    read_layout,
    read_mcap,
)
from benchmark.recording.recorder import RunRecorder
from benchmark.recording.schema import (
    EPOCH_NS,
    JSON_CHANNELS,
    STATS_FIELDS,
    STEP_NS,
    board_frames,
    events,
    foxglove_layout,
    iter_board_frames,
    versions,
)

__all__ = [
    "EPOCH_NS",
    "JSON_CHANNELS",
    "STATS_FIELDS",
    "STEP_NS",
    "EpisodeLog",
    "JsonDecoderFactory",
    "RunRecorder",
    "board_frames",
    "decoder_factories",
    "events",
    "foxglove_layout",
    "iter_board_frames",
    "read_header",
    "read_layout",
    "read_mcap",
    "speed_of_path",
    "subgoal_counts",
    "versions",
]
