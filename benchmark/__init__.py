"""RecallGrid: a benchmark for agents that must adapt to hidden, shifting rewards.

Importing the package registers the gymnasium ids ``RecallGrid/<Layout>-v0``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_names(package: str, homes: dict[str, str]) -> Callable[[str], Any]:
    """A package's module ``__getattr__`` that imports each name of ``homes`` (name -> module)
    on first use, so that importing the package loads none of them."""

    def __getattr__(name: str) -> Any:
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(homes[name]), name)

    return __getattr__


from benchmark.envs.registration import ENV_LAYOUTS, env_id, register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()


def score(*args, **kwargs):
    """Score a policy on the evaluation sets: see :func:`benchmark.scoring.score`."""
    from benchmark.scoring import score as _score

    return _score(*args, **kwargs)


__all__ = ["ENV_LAYOUTS", "__version__", "env_id", "lazy_names", "register_envs", "score"]
