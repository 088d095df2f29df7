"""Turning a submission string into a policy (this runs inside the policy's own process).

Accepted forms:

- a built-in name: ``random``, ``greedy``, ``optimal`` (privileged: reference only), ``belief``;
- ``package.module:factory``: an importable factory;
- ``path/to/file.py:factory``: a factory in a Python file;
- a saved torch policy: a directory (or its ``config.json``) holding ``config.json`` that names
  an architecture of ``baselines/`` and ``model.safetensors`` weights. Nothing is unpickled.

A factory is called with the :class:`benchmark.layouts.Layout` and returns a policy (see
:mod:`benchmark.policy`).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import NUM_ACTIONS, SUBGOAL_NONE
from benchmark.layouts import Layout

BUILTINS = ("random", "greedy", "optimal", "belief")


class SubmissionError(ValueError):
    """A submission that cannot be loaded; the message says why."""


class RandomPolicy:
    """Uniform random actions (recall included), seeded per episode for reproducibility."""

    name = "random"
    privileged = False

    def __init__(self, layout: Layout, seed: int = 0) -> None:
        self._seed = seed
        self._rng = np.random.Generator(np.random.PCG64(seed))

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        episode = int((info or {}).get("episode", 0))
        self._rng = np.random.Generator(np.random.PCG64([self._seed, episode]))

    def act(self, observation: dict[str, np.ndarray]) -> int:
        return int(self._rng.integers(NUM_ACTIONS))

    def subgoal(self) -> int:
        return SUBGOAL_NONE


def is_privileged(spec: str) -> bool:
    """Whether a submission string names a privileged (hidden-value reading) built-in."""
    return spec == "optimal"


def display_name(spec: str) -> str:
    """A short name for tables and file names."""
    if spec in BUILTINS:
        return spec
    p = Path(spec.split(":")[0])
    return (
        p.parent.name if p.name == "config.json" else p.stem if p.suffix else spec.replace(":", ".")
    )


def load_policy(spec: str, layout: Layout) -> Any:
    """The policy a submission string names, or :class:`SubmissionError`."""
    if spec == "random":
        return RandomPolicy(layout)
    if spec == "greedy":
        from benchmark.experts import GreedyExpert

        return GreedyExpert(layout)
    if spec == "optimal":
        from benchmark.experts import OptimalExpert

        return OptimalExpert(layout)
    if spec == "belief":
        from benchmark.belief import BeliefPlanner

        return BeliefPlanner(layout)
    path = Path(spec)
    if path.is_dir() or path.name == "config.json" or path.suffix == ".safetensors":
        return _load_checkpoint(path, layout)
    target, sep, factory_name = spec.rpartition(":")
    if not sep or not target or not factory_name:
        raise SubmissionError(
            f"submission {spec!r}: expected a built-in ({', '.join(BUILTINS)}), "
            "'package.module:factory', 'path/to/file.py:factory' or a checkpoint directory"
        )
    if target.endswith(".py"):
        file = Path(target)
        if not file.exists():
            raise SubmissionError(f"submission {spec!r}: no file {file}")
        mod_spec = importlib.util.spec_from_file_location(f"submission_{file.stem}", file)
        if mod_spec is None or mod_spec.loader is None:
            raise SubmissionError(f"submission {spec!r}: cannot import {file}")
        module = importlib.util.module_from_spec(mod_spec)
        try:
            mod_spec.loader.exec_module(module)
        except Exception as e:
            raise SubmissionError(f"submission {spec!r}: importing {file} failed: {e!r}") from e
    else:
        try:
            module = importlib.import_module(target)
        except Exception as e:
            raise SubmissionError(f"submission {spec!r}: cannot import {target}: {e!r}") from e
    factory = getattr(module, factory_name, None)
    if not callable(factory):
        raise SubmissionError(f"submission {spec!r}: {target} has no callable {factory_name!r}")
    try:
        policy = factory(layout)
    except Exception as e:
        raise SubmissionError(f"submission {spec!r}: {factory_name}(layout) raised {e!r}") from e
    if not callable(getattr(policy, "act", None)):
        raise SubmissionError(f"submission {spec!r}: the policy has no act(observation) method")
    return policy


def _load_checkpoint(path: Path, layout: Layout) -> Any:
    config = (
        path
        if path.name == "config.json"
        else (path.parent if path.is_file() else path) / "config.json"
    )
    if not config.exists():
        raise SubmissionError(f"checkpoint {path}: no config.json beside the weights")
    try:
        cfg = json.loads(config.read_text())
    except json.JSONDecodeError as e:
        raise SubmissionError(f"{config}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from e
    if "architecture" not in cfg:
        raise SubmissionError(f"{config}: missing field 'architecture'")
    try:
        checkpoints = importlib.import_module("baselines.checkpoints")
    except ImportError as e:
        raise SubmissionError(
            f"checkpoint {path}: loading torch policies needs the baselines extra "
            f"(pip install 'recallgrid[baselines]'): {e}"
        ) from e
    try:
        return checkpoints.load_policy(config.parent, layout)
    except Exception as e:
        raise SubmissionError(f"checkpoint {path}: {e}") from e
