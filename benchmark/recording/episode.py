"""One played episode, as the scorer hands it to the recorder and the recorder reads it back,
and what one episode measures: its speed against the optimal path, its subgoals reached."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmark.constants import SUBGOAL_NONE, SUBGOAL_RECALL


def subgoal_counts(
    subgoals: Sequence[int], actions: Sequence[int], picked: Sequence[int]
) -> tuple[int, int]:
    """(issued, reached) subgoals of one episode.

    A subgoal is issued when the reported subgoal changes to a new value other than
    ``SUBGOAL_NONE``; it is reached if, before the next one is issued, the agent picks up that
    item (item subgoals) or recalls (``SUBGOAL_RECALL``).
    """
    issued = reached = 0
    current, done = SUBGOAL_NONE, False
    for g, a, p in zip(subgoals, actions, picked, strict=True):
        if g != current:
            current, done = g, False
            if g != SUBGOAL_NONE:
                issued += 1
        if current == SUBGOAL_NONE or done:
            continue
        if (current == SUBGOAL_RECALL and a == 4) or (current >= 0 and p == current):
            reached += 1
            done = True
    return issued, reached


def speed_of_path(success: bool, steps: int, optimal_length: int) -> float:
    """|optimal| / |path| for a path that reaches the goal, else 0 (a recall counts as a step)."""
    return optimal_length / steps if success and steps > 0 else 0.0


@dataclass
class EpisodeLog:
    """Every step of one episode. Step ``k`` is: saw ``observations[k]``, did ``actions[k]``."""

    meta: dict[str, Any]  # layout, map_index, map_seed, evalset, evalset_sha256, policy, versions
    start_cell: int
    item_cells: list[int]
    item_types: list[int]
    hidden_values: list[float]  # (NUM_TYPES,) the true current values: for viewers, never agents
    optimal_length: int
    observations: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    subgoals: list[int] = field(default_factory=list)
    picked: list[int] = field(default_factory=list)  # item picked up by the step, -1 for none
    revealed: list[bool] = field(default_factory=list)  # the step revealed a type
    inventory: list[float] = field(default_factory=list)  # after the step
    positions: list[int] = field(default_factory=list)  # agent cell after the step
    success: bool = False
    status: str = "ok"  # ok | error | timeout | invalid
    message: str = ""

    def add_step(
        self, action: int, reward: float, subgoal: int | None, info: dict[str, Any], position: int
    ) -> None:
        """Append one step from the env's ``info`` (``picked``, ``revealed``, ``inventory``)."""
        self.actions.append(action)
        self.rewards.append(reward)
        self.subgoals.append(SUBGOAL_NONE if subgoal is None else int(subgoal))
        self.picked.append(info["picked"])
        self.revealed.append(len(info["revealed"]) > sum(self.revealed))
        self.inventory.append(info["inventory"])
        self.positions.append(position)

    def record(self) -> dict[str, Any]:
        """The per-episode row the metrics are computed from."""
        issued, reached = subgoal_counts(self.subgoals, self.actions, self.picked)
        return {
            "layout": self.meta.get("layout"),
            "map_index": self.meta.get("map_index"),
            "map_seed": self.meta.get("map_seed"),
            "success": bool(self.success),
            "steps": len(self.actions),
            "return": float(sum(self.rewards)),
            "recalls": sum(1 for a in self.actions if a == 4),
            "optimal_length": int(self.optimal_length),
            "subgoals_issued": issued,
            "subgoals_reached": reached,
            "status": self.status,
            "message": self.message,
        }
