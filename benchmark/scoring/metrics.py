"""The paper's four metrics (section 4) over a run and their confidence intervals.

The per-episode measures (a path's speed, its subgoals issued and reached) are
:mod:`benchmark.recording.episode`'s.

The live scorer and ``recallgrid rescore`` both compute a summary with :func:`summarize`, from
the same per-episode fields, so a log re-scores to exactly the live result.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmark.recording.episode import speed_of_path

STATUSES = ("ok", "error", "timeout", "invalid")
BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = 0


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The 95% Wilson score interval of a rate."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def bootstrap_interval(x: np.ndarray) -> tuple[float, float]:
    """The 95% percentile-bootstrap interval of a mean (fixed seed: deterministic)."""
    if len(x) == 0:
        return (math.nan, math.nan)
    rng = np.random.Generator(np.random.PCG64(BOOTSTRAP_SEED))
    idx = rng.integers(0, len(x), size=(BOOTSTRAP_SAMPLES, len(x)))
    means = x[idx].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return (float(lo), float(hi))


def summarize(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The metrics of one (policy, layout) run from its per-episode records.

    Each record has: ``success`` (bool), ``steps``, ``return``, ``recalls``,
    ``optimal_length``, ``subgoals_issued``, ``subgoals_reached``, ``status``.
    Low success is ``None`` ("not applicable") when no subgoal was ever issued.
    """
    n = len(episodes)
    success = np.array([bool(e["success"]) for e in episodes], bool)
    steps = np.array([int(e["steps"]) for e in episodes], np.int64)
    returns = np.array([float(e["return"]) for e in episodes], np.float64)
    recalls = np.array([int(e["recalls"]) for e in episodes], np.int64)
    speed = np.array(
        [
            speed_of_path(bool(e["success"]), int(e["steps"]), int(e["optimal_length"]))
            for e in episodes
        ],
        np.float64,
    )
    issued = sum(int(e["subgoals_issued"]) for e in episodes)
    reached = sum(int(e["subgoals_reached"]) for e in episodes)
    statuses = {s: sum(1 for e in episodes if e["status"] == s) for s in STATUSES}
    k = int(success.sum())
    return {
        "episodes": n,
        "success_rate": k / n if n else math.nan,
        "success_rate_ci": wilson_interval(k, n),
        "low_success_rate": reached / issued if issued else None,
        "low_success_rate_ci": wilson_interval(reached, issued) if issued else None,
        "rewards_per_episode": float(returns.mean()) if n else math.nan,
        "rewards_per_episode_ci": bootstrap_interval(returns),
        "speed_wrt_optimal": float(speed.mean()) if n else math.nan,
        "speed_wrt_optimal_ci": bootstrap_interval(speed),
        "mean_steps": float(steps.mean()) if n else math.nan,
        "recalls_per_episode": float(recalls.mean()) if n else math.nan,
        "subgoals_issued": issued,
        "subgoals_reached": reached,
        "statuses": statuses,
    }
