"""RecallGrid: a benchmark for agents that must adapt to hidden, shifting rewards.

Importing the package registers the gymnasium ids ``RecallGrid/<Layout>-v0``.
"""

from __future__ import annotations

import importlib
import importlib.resources
from collections.abc import Callable
from pathlib import Path
from typing import Any


def lazy_names(package: str, homes: dict[str, str]) -> Callable[[str], Any]:
    """A package's module ``__getattr__`` that imports each name of ``homes`` (name -> module)
    on first use, so that importing the package loads none of them."""

    def __getattr__(name: str) -> Any:
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(homes[name]), name)

    return __getattr__


def shipped_folder(package: str, checkout_folder: str) -> Path:
    """A data folder the wheel ships as the package ``package`` (``benchmark.layout_files``,
    ``benchmark.dataset_cards``), or, in a source checkout imported from its root without an
    editable install (where that mapping does not exist), the checkout's ``checkout_folder``."""
    try:
        return Path(str(importlib.resources.files(package)))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / checkout_folder


from benchmark.envs.registration import ENV_LAYOUTS, env_id, register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()


def score(*args, **kwargs):
    """Score a policy on the evaluation sets: see :func:`benchmark.scoring.score`."""
    from benchmark.scoring import score as _score

    return _score(*args, **kwargs)


__all__ = [
    "ENV_LAYOUTS",
    "__version__",
    "env_id",
    "lazy_names",
    "register_envs",
    "score",
    "shipped_folder",
]
