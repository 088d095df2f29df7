"""The maps the baselines train and validate on: training seeds only, never evaluation ones.

Online training maps are drawn at random from :data:`TRAIN_MAP_SEEDS`; the validation maps
behind the training curves are the fixed seeds from :data:`VALIDATION_SEED_START`. Both ranges
lie below the evaluation sets' seeds (``benchmark.datasets.EVAL_SEED_START``).
"""

from __future__ import annotations

import numpy as np

from benchmark.experts import optimal_plan
from benchmark.experts.rollout import BatchPolicy, run_batch
from benchmark.maps.generator import Map, generate_map
from benchmark.maps.layouts import Layout

TRAIN_MAP_SEEDS = (0, 900_000_000)
VALIDATION_SEED_START = 900_000_000


def training_maps(layout: Layout, rng: np.random.Generator, k: int) -> list[Map]:
    """``k`` fresh training maps, their seeds drawn from ``rng``."""
    return [generate_map(layout, int(s)) for s in rng.integers(*TRAIN_MAP_SEEDS, size=k)]


class Validation:
    """A fixed set of validation maps and their optimal lengths."""

    def __init__(self, layout: Layout, n: int) -> None:
        self.layout = layout
        seeds = range(VALIDATION_SEED_START, VALIDATION_SEED_START + n)
        self.maps = [generate_map(layout, s) for s in seeds]
        self.optimal = np.array([len(optimal_plan(layout, m)) for m in self.maps])

    def evaluate(self, policy: BatchPolicy) -> dict[str, float]:
        """Success rate, mean return and speed wrt optimal of a batched policy on the maps."""
        roll = run_batch(self.layout, self.maps, policy)
        success = roll.success
        speed = np.where(success, self.optimal / np.maximum(roll.lengths, 1), 0.0)
        return {
            "val_success": float(success.mean()),
            "val_return": float(roll.returns.mean()),
            "val_speed": float(speed.mean()),
        }
