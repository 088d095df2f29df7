"""Built-in agents: the paper's greedy and optimal experts, the belief planner, a random policy,
and batched rollouts of experts over the core (for datasets and figures).

The optimal expert is privileged (it reads hidden values): a reference, never a submission.
"""

from __future__ import annotations

from benchmark.experts.belief import BeliefPlanner
from benchmark.experts.greedy import GreedyExpert, greedy_choice
from benchmark.experts.optimal import OptimalExpert, Plans, optimal_plan, optimal_plans
from benchmark.experts.random_policy import RandomPolicy
from benchmark.experts.rollout import BatchPolicy, Rollout, greedy_batch, run_batch

__all__ = [
    "BatchPolicy",
    "BeliefPlanner",
    "GreedyExpert",
    "OptimalExpert",
    "Plans",
    "RandomPolicy",
    "Rollout",
    "greedy_batch",
    "greedy_choice",
    "optimal_plan",
    "optimal_plans",
    "run_batch",
]
