"""A run's results: the versions it depends on, ``summary.json`` and ``episodes.parquet``, the
printed table, and a summary recomputed from a recording."""

from __future__ import annotations

import hashlib
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.recording.episode import EpisodeLog
from benchmark.scoring.metrics import summarize


def versions() -> dict[str, str]:
    """The package versions a result depends on."""
    import gymnasium

    import benchmark

    return {
        "recallgrid": benchmark.__version__,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
    }


@dataclass
class LayoutResult:
    """One layout's summary and episode logs."""

    layout: str
    summary: dict[str, Any]
    episodes: list[EpisodeLog] = field(repr=False)


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_results(
    out_dir: Path,
    doc: dict[str, Any],
    results: list[LayoutResult],
    recordings: tuple[str, ...] | list[str] = (),
) -> None:
    """``episodes.parquet``, then ``summary.json`` naming its SHA-256 and that of each of the
    run's recordings (``recordings/<name>.mcap`` and ``.rrd``), each written to a temp file then
    renamed. ``doc`` gains the ``files`` field."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [dict(e.record(), policy=doc["policy"]) for r in results for e in r.episodes]
    table = pa.Table.from_pylist(rows)
    tmp = out_dir / "episodes.parquet.tmp"
    pq.write_table(table, tmp)
    tmp.replace(out_dir / "episodes.parquet")
    files = {"episodes.parquet": file_sha256(out_dir / "episodes.parquet")}
    for name in recordings:
        for suffix in (".mcap", ".rrd"):
            rel = f"recordings/{name}{suffix}"
            if (out_dir / rel).exists():
                files[rel] = file_sha256(out_dir / rel)
    doc["files"] = files
    tmp = out_dir / "summary.json.tmp"
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    tmp.replace(out_dir / "summary.json")


def format_table(doc: dict[str, Any]) -> Any:
    """A rich table of a summary: the paper's four metrics per layout."""
    from rich.table import Table

    t = Table(title=f"{doc['name']}{' (privileged reference)' if doc['privileged'] else ''}")
    for col in (
        "Layout",
        "Success Rate",
        "Low Success Rate",
        "Rewards/Episode",
        "Speed wrt. Optimal",
        "Failures",
    ):
        t.add_column(col, justify="left" if col == "Layout" else "right")
    for lay, s in doc["layouts"].items():
        lo, hi = s["success_rate_ci"]
        low = "n/a" if s["low_success_rate"] is None else f"{s['low_success_rate']:.3f}"
        fails = sum(v for k, v in s["statuses"].items() if k != "ok")
        t.add_row(
            lay,
            f"{s['success_rate']:.3f} [{lo:.2f}, {hi:.2f}]",
            low,
            f"{s['rewards_per_episode']:.2f}",
            f"{s['speed_wrt_optimal']:.3f}",
            str(fails),
        )
    return t


def rescore(path: str | Path) -> dict[str, Any]:
    """The run's summary recomputed from the recording; equals the live scorer's."""
    from benchmark.recording.reader import read_mcap as _read_mcap

    _, episodes, _ = _read_mcap(path, observations=False)
    return summarize([ep.record() for ep in episodes])
