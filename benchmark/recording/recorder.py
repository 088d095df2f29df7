"""Episode recordings: one ``.mcap`` and one ``.rrd`` per run, written as the episodes finish.

:class:`RunRecorder` takes the :class:`~benchmark.recording.episode.EpisodeLog` of each played
episode and appends it to ``<run_name>.mcap.part`` (one finished, flushed chunk per episode, so
a killed run leaves every finished episode readable) and ``<run_name>.rrd.part``; ``close()``
publishes ``<run_name>.mcap`` and ``<run_name>.rrd`` by atomic rename, ``abort()`` (or an
exception out of ``with RunRecorder(...)``) finishes the files under their ``.part`` names.
:func:`~benchmark.recording.reader.read_mcap` reads every complete episode back, exactly, from a
finished, truncated or ``.part`` file; :func:`benchmark.scoring.rescore` re-scores it.

Cost
----
About 6 ms of CPU per greedy episode on the 2-core CI machine (MCAP ~4.4, most of it the
16-pixel-a-cell board frames going through foxglove-sdk's writer; RRD ~1.6), on the scorer's
process, while the workers play; ``python scripts/bench_recording.py`` measures it.
``image_cell=4`` brings the MCAP back to ~1.7 ms (values are then not drawn).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from benchmark.maps.layouts import Layout, format_layout
from benchmark.recording.episode import EpisodeLog
from benchmark.recording.mcap_writer import McapWriter
from benchmark.recording.rrd_writer import RrdWriter
from benchmark.recording.schema import IMAGE_CELL, versions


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
        self._mcap = McapWriter(_part(self.mcap_path), header, layout, image_cell) if mcap else None
        self._rrd = RrdWriter(_part(self.rrd_path), header, layout) if rrd else None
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
