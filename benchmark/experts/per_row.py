"""Batched play of a map-by-map policy: one instance of it per row of a lockstep run.

``PerRow(make)`` gives ``reset_batch`` / ``act_batch`` / ``subgoal_batch`` to any policy with
``act`` (and optionally ``reset`` and ``subgoal``): row ``b`` is played by its own instance
``make()``, called exactly as map-by-map play calls it, so the episodes are the same to the
byte. A row whose episode has ended keeps its last observation in a lockstep run; its ``steps``
then stays put, and its instance is not called again.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from benchmark.constants import SUBGOAL_NONE


class PerRow:
    """The batched protocol over one ``make()`` instance per row."""

    def __init__(self, make: Callable[[], Any]) -> None:
        self._make = make
        self._rows: list[Any] = []

    def reset_batch(self, observations: dict[str, np.ndarray], info: Any = None) -> None:
        n = len(observations["position"])
        self._rows = [self._make() for _ in range(n)]
        self._steps = np.full(n, -1, np.int64)  # each row's steps when it last acted
        self._actions = np.zeros(n, np.int64)
        self._subgoals = np.full(n, SUBGOAL_NONE, np.int64)
        for b, policy in enumerate(self._rows):
            reset = getattr(policy, "reset", None)
            if callable(reset):
                reset(_row(observations, b), None if info is None else dict(info))

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        steps = np.asarray(observations["steps"], np.int64).reshape(len(self._rows))
        for b in np.flatnonzero(steps != self._steps).tolist():
            policy = self._rows[b]
            self._actions[b] = policy.act(_row(observations, b))
            subgoal = getattr(policy, "subgoal", None)
            if callable(subgoal):
                self._subgoals[b] = subgoal()
        self._steps = steps.copy()
        return self._actions.copy()

    def subgoal_batch(self) -> np.ndarray:
        return self._subgoals.copy()


def _row(observations: dict[str, np.ndarray], b: int) -> dict[str, np.ndarray]:
    return {k: v[b] for k, v in observations.items()}


__all__ = ["PerRow"]
