"""RecallGrid: a benchmark for agents that must adapt to hidden, shifting rewards.

Importing the package registers the gymnasium ids ``RecallGrid/<Layout>-v0``.
"""

from __future__ import annotations

from benchmark.envs.registration import ENV_LAYOUTS, env_id, register_envs

__version__ = "0.1.0"

register_envs()


def score(*args, **kwargs):
    """Score a policy on the evaluation sets: see :func:`benchmark.scoring.score`."""
    from benchmark.scoring import score as _score

    return _score(*args, **kwargs)


__all__ = ["ENV_LAYOUTS", "__version__", "env_id", "register_envs", "score"]
