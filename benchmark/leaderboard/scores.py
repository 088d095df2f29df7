"""Score files: the committed scorer summaries, and the trained baselines' seeds gathered."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

METRICS = ("success_rate", "low_success_rate", "rewards_per_episode", "speed_wrt_optimal")


def load_scores(scores_dir: Path) -> list[dict[str, Any]]:
    """Every score file (a scorer ``summary.json``) in ``scores_dir``, by file name, each with
    its fresh-set run under ``fresh`` if ``scores_dir/fresh/`` has one of the same name; then the
    trained baselines of ``scores_dir/baselines/<method>/<layout>-seed<S>.json``, one entry per
    method with the per-seed summaries of each layout under ``seeds``."""
    docs = []
    for path in sorted(scores_dir.glob("*.json")):
        doc = json.loads(path.read_text())
        doc.setdefault("method", path.stem)
        fresh = scores_dir / "fresh" / path.name  # the same submission on a fresh set
        if fresh.exists():
            doc["fresh"] = json.loads(fresh.read_text())
        docs.append(doc)
    order = {name: i for i, name in enumerate(BASELINE_ORDER)}
    folders = sorted((scores_dir / "baselines").glob("*/"), key=lambda p: order.get(p.name, 99))
    for folder in folders:
        seeds: dict[str, list[dict[str, Any]]] = {}
        label = folder.name
        for path in sorted(folder.glob("*.json")):
            doc = json.loads(path.read_text())
            label = doc.get("method", label)
            for lay, summary in doc["layouts"].items():
                seeds.setdefault(lay, []).append(summary)
        docs.append({"method": label, "seeds": seeds, "layouts": {}})
    return docs


# The paper's row order (baselines.methods names).
BASELINE_ORDER = ("base", "cql", "cql-star", "cql-r", "cql-star-r", "ip", "ip-mr", "rh-mr", "rl2")


def seed_stats(summaries: list[dict[str, Any]], key: str) -> tuple[float, float] | None:
    """(mean, std) of one metric over seeds (None if no seed has it)."""
    vals = [s[key] for s in summaries if s.get(key) is not None]
    if not vals:
        return None
    mean = sum(vals) / len(vals)
    std = (sum((v - mean) ** 2 for v in vals) / len(vals)) ** 0.5
    return mean, std
