"""Built-in agents: the paper's greedy and optimal experts, the belief planner, a random policy,
and batched rollouts of experts over the core (for datasets and figures).

The optimal expert is privileged (it reads hidden values): a reference, never a submission.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from benchmark import lazy_names

if TYPE_CHECKING:
    from benchmark.experts.belief import BeliefPlanner
    from benchmark.experts.greedy import GreedyExpert, greedy_choice
    from benchmark.experts.optimal import OptimalExpert, Plans, optimal_plan, optimal_plans
    from benchmark.experts.per_row import PerRow
    from benchmark.experts.random_policy import RandomPolicy
    from benchmark.experts.rollout import BatchPolicy, Rollout, greedy_batch, run_batch

# Each name's module, loaded on first use: a policy's process loads only the expert it runs.
_HOME = {
    "BeliefPlanner": "benchmark.experts.belief",
    "GreedyExpert": "benchmark.experts.greedy",
    "greedy_choice": "benchmark.experts.greedy",
    "OptimalExpert": "benchmark.experts.optimal",
    "Plans": "benchmark.experts.optimal",
    "optimal_plan": "benchmark.experts.optimal",
    "optimal_plans": "benchmark.experts.optimal",
    "PerRow": "benchmark.experts.per_row",
    "RandomPolicy": "benchmark.experts.random_policy",
    "BatchPolicy": "benchmark.experts.rollout",
    "Rollout": "benchmark.experts.rollout",
    "greedy_batch": "benchmark.experts.rollout",
    "run_batch": "benchmark.experts.rollout",
}


__getattr__ = lazy_names(__name__, _HOME)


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
