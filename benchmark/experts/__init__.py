"""Built-in agents: the paper's greedy and optimal experts, the belief planner, a random policy,
and batched rollouts of experts over the core (for datasets and figures).

The optimal expert is privileged (it reads hidden values): a reference, never a submission.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from benchmark.experts.belief import BeliefPlanner
    from benchmark.experts.greedy import GreedyExpert, greedy_choice
    from benchmark.experts.optimal import OptimalExpert, Plans, optimal_plan, optimal_plans
    from benchmark.experts.per_row import PerRow
    from benchmark.experts.random_policy import RandomPolicy
    from benchmark.experts.rollout import BatchPolicy, Rollout, greedy_batch, run_batch

# Each name's module, loaded on first use: a policy's process loads only the expert it runs.
_HOME = {
    "BeliefPlanner": "belief",
    "GreedyExpert": "greedy",
    "greedy_choice": "greedy",
    "OptimalExpert": "optimal",
    "Plans": "optimal",
    "optimal_plan": "optimal",
    "optimal_plans": "optimal",
    "PerRow": "per_row",
    "RandomPolicy": "random_policy",
    "BatchPolicy": "rollout",
    "Rollout": "rollout",
    "greedy_batch": "rollout",
    "run_batch": "rollout",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)


__all__ = [
    "BatchPolicy",
    "BeliefPlanner",
    "GreedyExpert",
    "OptimalExpert",
    "PerRow",
    "Plans",
    "RandomPolicy",
    "Rollout",
    "greedy_batch",
    "greedy_choice",
    "optimal_plan",
    "optimal_plans",
    "run_batch",
]
