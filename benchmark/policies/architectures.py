"""Saved policies by architecture: the registry that turns a checkpoint folder into a policy.

A checkpoint folder holds ``config.json``, whose ``architecture`` field names an entry point of
the ``recallgrid.architectures`` group; the entry point is a loader
``load(folder: Path, config: dict, layout: Layout) -> policy``. The ``baselines`` package
registers ``baselines.hdqn`` and ``baselines.rl2``; a third party ships its own architecture
by declaring an entry point in its own package::

    [project.entry-points."recallgrid.architectures"]
    "mylab.transformer" = "mylab.recallgrid:load_checkpoint"

The core never imports an architecture package itself: scoring a checkpoint needs only the
package that its config names.
"""

from __future__ import annotations

import json
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any

from benchmark.maps.layouts import Layout

GROUP = "recallgrid.architectures"
CONFIG = "config.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded; the message names the file and field."""


def architectures() -> dict[str, EntryPoint]:
    """The installed architectures: name -> entry point."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def config_path(path: Path) -> Path:
    """The ``config.json`` of a checkpoint given as its folder, its config or a weights file."""
    path = Path(path)
    if path.name == CONFIG:
        return path
    return (path.parent if path.is_file() else path) / CONFIG


def read_config(path: Path) -> dict[str, Any]:
    """The parsed ``config.json`` of a checkpoint, with an ``architecture`` field."""
    config = config_path(path)
    if not config.exists():
        raise CheckpointError(f"checkpoint {path}: no {CONFIG} beside the weights")
    try:
        cfg = json.loads(config.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{config}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from e
    if not isinstance(cfg, dict) or not isinstance(cfg.get("architecture"), str):
        raise CheckpointError(f"{config}: missing field 'architecture' (a string)")
    return cfg


def load_checkpoint(path: Path, layout: Layout) -> Any:
    """The policy saved in a checkpoint, built by the loader its architecture names."""
    cfg = read_config(path)
    name = cfg["architecture"]
    found = architectures()
    hint = " (pip install 'recallgrid[baselines]')" if name.startswith("baselines.") else ""
    if name not in found:
        known = ", ".join(sorted(found)) or "none"
        raise CheckpointError(
            f"{config_path(path)}: field 'architecture' is {name!r}, which no installed package "
            f"provides{hint}; installed architectures: {known}"
        )
    try:
        loader = found[name].load()
    except ImportError as e:
        raise CheckpointError(
            f"checkpoint {path}: architecture {name!r} failed to import{hint}: {e}"
        ) from None
    folder = config_path(path).parent
    try:
        return loader(folder, cfg, layout)
    except CheckpointError:
        raise
    except Exception as e:
        raise CheckpointError(f"checkpoint {path}: {e}") from e
