"""One played episode, as the scorer hands it to the recorder and the recorder reads it back."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmark.constants import SUBGOAL_NONE
from benchmark.metrics import subgoal_counts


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
