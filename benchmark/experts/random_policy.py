"""The random policy: uniform actions, recall included, seeded per episode (the floor)."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmark.constants import NUM_ACTIONS, SUBGOAL_NONE
from benchmark.core.interface import observation_seed
from benchmark.maps.layouts import Layout


class RandomPolicy:
    """Uniform random actions (recall included), seeded per episode for reproducibility."""

    name = "random"
    privileged = False

    def __init__(self, layout: Layout, seed: int = 0) -> None:
        self._seed = seed
        self._rng = np.random.Generator(np.random.PCG64(seed))

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        episode = observation_seed(observation)  # the scorer names no map
        self._rng = np.random.Generator(np.random.PCG64([self._seed, episode]))

    def act(self, observation: dict[str, np.ndarray]) -> int:
        return int(self._rng.integers(NUM_ACTIONS))

    def subgoal(self) -> int:
        return SUBGOAL_NONE

    # The batched protocol: each row draws from its own stream, as it would alone.

    def reset_batch(self, observations: dict[str, np.ndarray], info: Any = None) -> None:
        rows = [
            {k: v[b] for k, v in observations.items()} for b in range(len(observations["position"]))
        ]
        self._rngs = [
            np.random.Generator(np.random.PCG64([self._seed, observation_seed(o)])) for o in rows
        ]

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        return np.array([int(r.integers(NUM_ACTIONS)) for r in self._rngs], np.int64)
