"""The rules core: the batched state and its compiled step (the rules, in one place), the one
function that decides what the agent sees, and the exact solver over the same rules.

Its names load on first use, so that :mod:`benchmark.core.interface` (what a policy's process
needs) imports without numba or gymnasium.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from benchmark import lazy_names

if TYPE_CHECKING:
    from benchmark.core.interface import OBS_KEYS, check_action, record_dtype
    from benchmark.core.observation import observation_space, observe
    from benchmark.core.rules import State, init_state, reset_slots, step
    from benchmark.core.solver import Plan, solve

_HOME = {
    "OBS_KEYS": "benchmark.core.interface",
    "check_action": "benchmark.core.interface",
    "record_dtype": "benchmark.core.interface",
    "observation_space": "benchmark.core.observation",
    "observe": "benchmark.core.observation",
    "State": "benchmark.core.rules",
    "init_state": "benchmark.core.rules",
    "reset_slots": "benchmark.core.rules",
    "step": "benchmark.core.rules",
    "Plan": "benchmark.core.solver",
    "solve": "benchmark.core.solver",
}


__getattr__ = lazy_names(__name__, _HOME)


__all__ = [
    "OBS_KEYS",
    "Plan",
    "State",
    "check_action",
    "init_state",
    "observation_space",
    "observe",
    "record_dtype",
    "reset_slots",
    "solve",
    "step",
]
