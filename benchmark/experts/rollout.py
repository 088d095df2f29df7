"""Batched rollouts: play many maps of one layout at once with a batched policy.

The datasets builder and the baselines' training maps use this; the rules stay in
:mod:`benchmark.core.rules`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from benchmark.constants import SUBGOAL_NONE
from benchmark.core.observation import observe
from benchmark.core.rules import State, init_state, step
from benchmark.experts.greedy import greedy_choice
from benchmark.maps.generator import Map
from benchmark.maps.layouts import Layout

# A batched policy: the state's public view in, (actions, subgoals) out, both (B,) int64.
# It receives the core state, so only built-in experts use this path; submissions go through
# the scorer's isolation and see observations only.
BatchPolicy = Callable[[State], tuple[np.ndarray, np.ndarray]]


def greedy_batch(state: State) -> tuple[np.ndarray, np.ndarray]:
    """The greedy expert over a whole batch (reads only what the agent can see)."""
    return greedy_choice(state.layout, state.pos, state.item_cells, state.present)


@dataclass
class Rollout:
    """Every step of every episode, flattened episode by episode, in step order."""

    episode: np.ndarray  # (S,) int64: index into the maps given
    step: np.ndarray  # (S,) int64: step index within the episode, from 0
    action: np.ndarray  # (S,) int64
    subgoal: np.ndarray  # (S,) int64: item index, SUBGOAL_RECALL, or SUBGOAL_NONE
    reward: np.ndarray  # (S,) float64
    terminated: np.ndarray  # (S,) bool
    truncated: np.ndarray  # (S,) bool
    picked: np.ndarray  # (S,) int64
    inventory: np.ndarray  # (S,) float64: after the step
    observations: dict[str, np.ndarray] | None  # key -> (S, ...): what the agent saw before acting
    final: State  # the batch after its last step

    @property
    def lengths(self) -> np.ndarray:
        """(E,) steps per episode."""
        return self.final.steps.copy()

    @property
    def returns(self) -> np.ndarray:
        """(E,) summed rewards per episode."""
        return np.bincount(self.episode, weights=self.reward, minlength=self.final.batch_size)

    @property
    def success(self) -> np.ndarray:
        """(E,) goal score reached."""
        return self.final.inventory >= self.final.layout.goal_score


def run_batch(
    layout: Layout, maps: Sequence[Map], policy: BatchPolicy, with_observations: bool = False
) -> Rollout:
    """Play every map to its end with ``policy``; ``with_observations`` keeps what it saw."""
    state = init_state(layout, maps)
    chunks: list[dict[str, np.ndarray]] = []
    obs_chunks: list[dict[str, np.ndarray]] = []
    while not state.done.all():
        live = np.flatnonzero(~state.done)
        if with_observations:
            obs_chunks.append(observe(state, live))
        steps_before = state.steps[live].copy()
        actions, subgoals = policy(state)
        t = step(state, np.asarray(actions, np.int64))
        chunks.append(
            {
                "episode": live,
                "step": steps_before,
                "action": np.asarray(actions, np.int64)[live],
                "subgoal": np.asarray(subgoals, np.int64)[live],
                "reward": t["reward"][live],
                "terminated": t["terminated"][live],
                "truncated": t["truncated"][live],
                "picked": t["picked"][live],
                "inventory": state.inventory[live].copy(),
            }
        )
    cols = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    order = np.lexsort((cols["step"], cols["episode"]))
    cols = {k: v[order] for k, v in cols.items()}
    observations = None
    if with_observations:
        observations = {k: np.concatenate([c[k] for c in obs_chunks])[order] for k in obs_chunks[0]}
    return Rollout(**cols, observations=observations, final=state)


__all__ = ["SUBGOAL_NONE", "BatchPolicy", "Rollout", "greedy_batch", "run_batch"]
