"""The rules core: the batched state and its compiled step (the rules, in one place), the one
function that decides what the agent sees, and the exact solver over the same rules."""

from __future__ import annotations

from benchmark.core.observation import OBS_KEYS, observation_space, observe
from benchmark.core.rules import State, init_state, reset_slots, step
from benchmark.core.solver import Plan, solve

__all__ = [
    "OBS_KEYS",
    "Plan",
    "State",
    "init_state",
    "observation_space",
    "observe",
    "reset_slots",
    "solve",
    "step",
]
