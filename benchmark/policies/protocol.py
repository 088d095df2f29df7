"""The policy protocol every submission follows.

A policy is any object with ``act(observation) -> action``: it receives the observation dict of
:func:`benchmark.core.observation.observation_space` (read-only arrays) and returns an int in 0-4.
Optional members:

- ``reset(observation, info)``: called at the start of each episode with the first observation
  and info: ``layout`` (its name), ``horizon`` and ``goal_score``. Nothing names the map: no
  index, seed or play order. A policy that needs randomness seeds it from the first observation
  (:func:`benchmark.core.interface.observation_seed`) to stay reproducible.
- ``subgoal() -> int``: hierarchical policies report the subgoal behind the action they last
  returned: an item index (``>= 0``), ``SUBGOAL_RECALL`` (-1: recall / the initial position), or
  ``SUBGOAL_NONE`` (-2). The scorer's low success rate counts the share of issued subgoals
  reached before the next one is issued.
- ``privileged = True``: the policy reads hidden values (the optimal expert); the scorer hands
  it the map in ``info["map"]`` and marks its scores as a reference, not a result.
- ``act_batch(observations) -> actions``, with ``reset_batch(observations, info)`` and
  ``subgoal_batch() -> subgoals`` optional: the batched protocol. Every map of a layout plays in
  lockstep, one call a step; ``observations`` has a leading batch axis (row ``b`` is always the
  same map) and a row whose episode has ended keeps its last observation (its action is not
  used). :class:`benchmark.experts.PerRow` gives it to any policy with ``act``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from benchmark.constants import SUBGOAL_NONE, SUBGOAL_RECALL

Observation = dict[str, np.ndarray]


@runtime_checkable
class Policy(Protocol):
    """Anything with ``act``; see the module docstring for the optional members."""

    def act(self, observation: Observation) -> int: ...


def has_subgoals(policy: Any) -> bool:
    """Whether the policy reports subgoals."""
    return callable(getattr(policy, "subgoal", None))


__all__ = ["SUBGOAL_NONE", "SUBGOAL_RECALL", "Observation", "Policy", "has_subgoals"]
