"""Turning a submission string into a policy (this runs inside the policy's own process).

Accepted forms:

- a built-in name: ``random``, ``greedy``, ``optimal`` (privileged: reference only), ``belief``;
- ``package.module:factory``: an importable factory;
- ``path/to/file.py:factory``: a factory in a Python file;
- a saved policy: a directory (or its ``config.json``) holding ``config.json`` that names an
  architecture (:mod:`benchmark.policies.architectures`) and its weights. Nothing is unpickled.

A factory is called with the :class:`benchmark.maps.layouts.Layout` and returns a policy (see
:mod:`benchmark.policies.protocol`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
from pathlib import Path
from typing import Any

from benchmark.maps.layouts import Layout
from benchmark.policies.architectures import CheckpointError, load_checkpoint

BUILTINS = ("random", "greedy", "optimal", "belief")


class SubmissionError(ValueError):
    """A submission that cannot be loaded; the message says why."""


def is_privileged(spec: str) -> bool:
    """Whether a submission string names a privileged (hidden-value reading) built-in."""
    return spec == "optimal"


def display_name(spec: str) -> str:
    """A short, file-name-safe name for tables and file names (never holds ``/``).

    ``greedy`` → ``greedy``; ``pkg.mod:make`` → ``pkg.mod.make``; ``dir/agent.py:make`` →
    ``agent``; a checkpoint folder (or its ``config.json``) at ``.../<layout>/<method>/seed<S>``,
    absolute or relative, with or without a trailing slash → ``<method>-<layout>-seed<S>``;
    any other folder → its name.
    """
    import os
    import re

    from benchmark.maps.layouts import LAYOUT_NAMES

    if spec in BUILTINS:
        return spec
    target, sep, _ = spec.rpartition(":")
    path = Path(spec)
    if sep and target and not path.exists():
        name = Path(target).stem if target.endswith(".py") else spec.replace(":", ".")
    else:
        if path.name == "config.json" or path.suffix == ".safetensors":
            path = path.parent
        parts = Path(os.path.abspath(path)).parts  # no trailing slash, no "." or ".."
        if len(parts) >= 4 and re.fullmatch(r"seed\d+", parts[-1]) and parts[-3] in LAYOUT_NAMES:
            name = f"{parts[-2]}-{parts[-3]}-{parts[-1]}"
        else:
            name = parts[-1] if len(parts) > 1 else "policy"
    safe = re.sub(r"[^A-Za-z0-9._+-]+", "-", name).strip(".-")
    return safe or "policy"


def load_policy(spec: str, layout: Layout, args: dict[str, Any] | None = None) -> Any:
    """The policy a submission string names, or :class:`SubmissionError`.

    ``args`` are keyword arguments for a factory (``--policy-arg key=value``), so that one file
    can serve several models; other forms take none."""
    if args and (spec in BUILTINS or not spec.rpartition(":")[1]):
        raise SubmissionError(
            f"submission {spec!r}: --policy-arg applies to module:factory and file.py:factory "
            "submissions only"
        )
    if spec == "random":
        from benchmark.experts.random_policy import RandomPolicy

        return RandomPolicy(layout)
    if spec == "greedy":
        from benchmark.experts.greedy import GreedyExpert

        return GreedyExpert(layout)
    if spec == "optimal":
        from benchmark.experts.optimal import OptimalExpert

        return OptimalExpert(layout)
    if spec == "belief":
        from benchmark.experts.belief import BeliefPlanner

        return BeliefPlanner(layout)
    path = Path(spec)
    if path.is_dir() or path.name == "config.json" or path.suffix == ".safetensors":
        try:
            return load_checkpoint(path, layout)
        except CheckpointError as e:
            raise SubmissionError(str(e)) from None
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
        policy = factory(layout, **(args or {}))
    except Exception as e:
        call = ", ".join(["layout", *(f"{k}={v!r}" for k, v in (args or {}).items())])
        raise SubmissionError(f"submission {spec!r}: {factory_name}({call}) raised {e!r}") from e
    if not callable(getattr(policy, "act", None)):
        raise SubmissionError(f"submission {spec!r}: the policy has no act(observation) method")
    return policy


def submission_sha256(spec: str) -> str | None:
    """A content hash of what a submission is: its file, or every file of its folder (a
    checkpoint, or the package of ``module:factory``), by relative path; None for built-ins,
    which the recallgrid version names."""
    if spec in BUILTINS:
        return None
    path = Path(spec)
    target = spec.rpartition(":")[0]
    if not (path.is_dir() or path.name == "config.json" or path.suffix == ".safetensors"):
        if target.endswith(".py"):
            path = Path(target)
        else:
            found = importlib.util.find_spec(target.split(".")[0]) if target else None
            if found is None or not found.origin:
                return None
            path = Path(found.origin)
            path = path.parent if path.name == "__init__.py" else path
    elif not path.is_dir():
        path = path.parent
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        if "__pycache__" in f.parts:
            continue
        h.update(f.relative_to(path).as_posix().encode() if f != path else f.name.encode())
        h.update(b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()
