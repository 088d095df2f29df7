"""The hierarchical agent's control loop: when the upper policy picks a subgoal, what the lower
policy does, and which subgoal is reported. One batched implementation serves training (many
maps through the batched core, with exploration) and scoring (a batch of one, greedy).

The upper policy is called when its subgoal is reached (the item is picked up; the initial
position is reached), when the subgoal's item has gone, or after ``period`` steps (n = 30 in the
paper). Its choices are the N items plus one extra: the initial position (IP methods, a subgoal
for the lower policy) or recall itself (RH methods, executed at once).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from baselines.features import cells, upper_dim, upper_features, upper_mask
from baselines.methods import Method
from baselines.networks import LowerQ, UpperQ, masked
from benchmark.constants import SUBGOAL_NONE, SUBGOAL_RECALL
from benchmark.maps.layouts import Layout

RECALL = 4


@dataclass
class Decision:
    """What the upper policy saw and did this step, for every slot."""

    need: np.ndarray  # (B,) bool: the slot chose a new subgoal this step
    features: np.ndarray  # (B, F) float32 upper features (rows where ``need``; zeros elsewhere)
    mask: np.ndarray  # (B, N + 1) bool: open upper choices (rows where ``need``)
    choice: np.ndarray  # (B,) int64: current upper choice (N: the extra one)
    goal_cell: np.ndarray  # (B,) int64: the lower policy's goal cell
    lower: np.ndarray  # (B,) bool: the action came from the lower policy


def explore(
    greedy: np.ndarray, mask: np.ndarray, eps: float, rng: np.random.Generator | None
) -> np.ndarray:
    """With probability ``eps`` per row, a uniformly random open choice instead of ``greedy``."""
    if rng is None or eps <= 0.0:
        return greedy
    rand = np.argmax(rng.random(mask.shape) * mask, axis=1)
    return np.where(rng.random(len(greedy)) < eps, rand, greedy)


class Controller:
    """Batched hierarchical acting over ``B`` slots (``begin(B)`` before the first ``act``)."""

    def __init__(
        self, layout: Layout, method: Method, upper: UpperQ, lower: LowerQ, period: int = 30
    ) -> None:
        self.layout, self.method = layout, method
        self.upper, self.lower = upper, lower
        self.period = period
        self.items = layout.board.num_items
        self.lower_mask = torch.tensor([True] * 4 + [method.lower_recall])
        self.begin(1)

    def begin(self, batch: int) -> None:
        self.choice = np.full(batch, -1, np.int64)
        self.age = np.zeros(batch, np.int64)

    def reset(self, slots: np.ndarray | list[int]) -> None:
        """New episodes in ``slots``: their next step calls the upper policy."""
        self.choice[slots] = -1
        self.age[slots] = 0

    def act(
        self,
        obs: dict[str, np.ndarray],
        eps: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> tuple[np.ndarray, np.ndarray, Decision]:
        """(actions, reported subgoals, decision) for a batch of observations."""
        n = self.items
        cols = self.layout.board.cols
        pos, start = cells(obs["position"], cols), cells(obs["start"], cols)
        item_cell = cells(obs["item_positions"], cols)
        rows = np.arange(len(pos))
        c = self.choice
        on_item = (c >= 0) & (c < n)
        gone = on_item & (obs["items_present"][rows, np.clip(c, 0, n - 1)] == 0)
        need = (c < 0) | (self.age >= self.period) | gone | ((c == n) & (pos == start))
        # The upper policy's inputs are built only for the slots that decide now.
        feats = np.zeros((len(pos), upper_dim(self.layout)), np.float32)
        mask = np.zeros((len(pos), n + 1), bool)
        if need.any():
            sub = {k: v[need] for k, v in obs.items()}
            feats[need] = upper_features(self.layout, sub)
            mask[need] = upper_mask(sub, self.method.upper_extra)
            with torch.no_grad():
                q = masked(self.upper(torch.from_numpy(feats[need])), torch.from_numpy(mask[need]))
            c[need] = explore(q.argmax(1).numpy(), mask[need], eps, rng)
            self.age[need] = 0
        goal_cell = np.where(c < n, item_cell[rows, np.clip(c, 0, n - 1)], start)
        direct = (c == n) & (self.method.upper_extra == "recall")
        with torch.no_grad():
            q = self.lower(torch.from_numpy(pos), torch.from_numpy(goal_cell))
            q = masked(q, self.lower_mask.expand_as(q))
        lmask = np.broadcast_to(self.lower_mask.numpy(), (len(pos), 5))
        actions = explore(q.argmax(1).numpy(), lmask, eps, rng)
        actions = np.where(direct, RECALL, actions)
        self.age += 1
        subgoals = np.where(c < n, c, SUBGOAL_RECALL)
        return actions, subgoals, Decision(need, feats, mask, c.copy(), goal_cell, ~direct)


class HierarchicalPolicy:
    """The trained agent as a submission (the protocol of :mod:`benchmark.policies.protocol`)."""

    privileged = False

    def __init__(self, controller: Controller, name: str = "hdqn") -> None:
        self.name = name
        self.controller = controller
        self._subgoal = SUBGOAL_NONE

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        self.controller.begin(1)
        self._subgoal = SUBGOAL_NONE

    def act(self, observation: dict[str, np.ndarray]) -> int:
        batch = {k: np.asarray(v)[None] for k, v in observation.items()}
        actions, subgoals, _ = self.controller.act(batch)
        self._subgoal = int(subgoals[0])
        return int(actions[0])

    def subgoal(self) -> int:
        """The item the agent heads for, or ``SUBGOAL_RECALL`` for the initial position."""
        return self._subgoal

    # The batched protocol: one forward pass a step for every map of a lockstep run.

    def reset_batch(self, observations: dict[str, np.ndarray], info: Any = None) -> None:
        self.controller.begin(len(observations["position"]))
        self._subgoals = np.full(len(observations["position"]), SUBGOAL_NONE, np.int64)

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        actions, self._subgoals, _ = self.controller.act(observations)
        return actions

    def subgoal_batch(self) -> np.ndarray:
        return self._subgoals
