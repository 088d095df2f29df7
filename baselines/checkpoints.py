"""Checkpoints: safetensors weights plus a JSON config, and the resume state of a run.

A checkpoint folder holds ``config.json`` (the architecture, the method, the training config,
the layout and how training went) and ``model.safetensors`` (the two Q-networks). Nothing is
ever unpickled: the scorer finds the loader of the architecture a config names through the
``recallgrid.architectures`` entry points (:func:`load_hdqn` here, ``baselines.rl2.load_rl2``),
which builds it and loads the weights strictly.

``resume.safetensors`` + ``resume.json`` hold everything a stopped run needs to continue to the
bit-identical result (networks, targets, optimisers, replay buffers, the batch of training maps,
random states), again without pickle: :func:`pack` splits any nest of dicts, lists, scalars,
arrays and tensors into JSON and a flat tensor dict.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from baselines.agent import Controller, HierarchicalPolicy
from baselines.features import upper_dim
from baselines.methods import ConfigError, TrainConfig
from baselines.networks import LowerQ, UpperQ
from benchmark.core.rules import State
from benchmark.maps.layouts import Layout

ARCHITECTURE = "baselines.hdqn"
ARCHITECTURES = (ARCHITECTURE, "baselines.rl2")
FORMAT_VERSION = 1
CONFIG, WEIGHTS = "config.json", "model.safetensors"
RESUME_JSON, RESUME_TENSORS = "resume.json", "resume.safetensors"


def build_networks(layout: Layout, hidden: int) -> tuple[UpperQ, LowerQ]:
    return (
        UpperQ(upper_dim(layout), layout.board.num_items, hidden),
        LowerQ(layout.board.num_cells, hidden),
    )


def atomic_write(path: Path, write: Any) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def write_checkpoint(
    folder: Path, tensors: dict[str, torch.Tensor], config: dict[str, Any]
) -> None:
    """Write ``model.safetensors`` then ``config.json`` (each atomically)."""
    tensors = {k: v.contiguous() for k, v in tensors.items()}
    atomic_write(folder / WEIGHTS, lambda p: save_file(tensors, str(p), metadata={"format": "pt"}))
    config = {"format_version": FORMAT_VERSION} | config
    text = json.dumps(config, indent=2, sort_keys=True) + "\n"
    atomic_write(folder / CONFIG, lambda p: p.write_text(text))


def save_checkpoint(
    folder: Path, cfg: TrainConfig, upper: UpperQ, lower: LowerQ, training: dict[str, Any]
) -> None:
    """A hierarchical agent's checkpoint."""
    tensors = {f"upper.{k}": v for k, v in upper.state_dict().items()}
    tensors |= {f"lower.{k}": v for k, v in lower.state_dict().items()}
    config = {
        "architecture": ARCHITECTURE,
        "method": cfg.spec.name,
        "label": cfg.spec.label,
        "layout": cfg.layout,
        "train": cfg.to_dict(),
        "training": training,
    }
    write_checkpoint(folder, tensors, config)


def read_config(folder: Path) -> dict[str, Any]:
    """``config.json`` of a checkpoint, checked for the fields every architecture has."""
    path = Path(folder) / CONFIG
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from None
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: expected a JSON object")
    for field, want in (("architecture", str), ("format_version", int), ("train", dict)):
        if field not in config:
            raise ConfigError(f"{path}: missing field {field!r}")
        if not isinstance(config[field], want):
            raise ConfigError(f"{path}: field {field!r} must be a {want.__name__}")
    if config["architecture"] not in ARCHITECTURES:
        raise ConfigError(
            f"{path}: field 'architecture' is {config['architecture']!r}; "
            f"this version of baselines knows {', '.join(map(repr, ARCHITECTURES))}"
        )
    if config["format_version"] != FORMAT_VERSION:
        raise ConfigError(
            f"{path}: field 'format_version' is {config['format_version']}, "
            f"expected {FORMAT_VERSION}"
        )
    return config


def check_layout(folder: Path, trained_on: str, layout: Layout) -> None:
    if trained_on != layout.key:
        raise ConfigError(
            f"{Path(folder) / CONFIG}: trained on layout {trained_on!r}, scored on {layout.key!r}"
        )


def load_weights(path: Path, nets: dict[str, torch.nn.Module]) -> None:
    """Load ``path`` strictly into ``nets`` (keys ``<prefix><parameter>``)."""
    try:
        tensors = load_file(str(path))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except Exception as e:  # safetensors raises its own error types for corrupt files
        raise ConfigError(f"{path}: cannot read safetensors: {e}") from None
    for prefix, net in nets.items():
        part = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
        try:
            net.load_state_dict(part, strict=True)
        except RuntimeError as e:
            raise ConfigError(f"{path}: weights do not fit the config: {e}") from None
        net.eval()


def load_networks(folder: Path, layout: Layout) -> tuple[TrainConfig, UpperQ, LowerQ]:
    """The training config and the two networks of a hierarchical checkpoint, for ``layout``."""
    folder = Path(folder)
    config = read_config(folder)
    if config["architecture"] != ARCHITECTURE:
        raise ConfigError(f"{folder / CONFIG}: not a {ARCHITECTURE} checkpoint")
    cfg = TrainConfig.from_dict(config["train"], where=f"{folder / CONFIG}: field 'train'")
    check_layout(folder, cfg.layout, layout)
    upper, lower = build_networks(layout, cfg.hidden)
    load_weights(folder / WEIGHTS, {"upper.": upper, "lower.": lower})
    return cfg, upper, lower


def load_hdqn(folder: Path, config: dict[str, Any], layout: Layout) -> HierarchicalPolicy:
    """A saved hierarchical agent as a submission: the ``baselines.hdqn`` entry point of
    ``recallgrid.architectures``, which the scorer calls for such a checkpoint folder."""
    torch.set_num_threads(1)
    cfg, upper, lower = load_networks(folder, layout)
    controller = Controller(layout, cfg.spec, upper, lower, cfg.upper_period)
    return HierarchicalPolicy(controller, name=f"{cfg.spec.label} seed {cfg.seed}")


# --------------------------------------------------------------------------------------------
# Resume state: any nest of containers, scalars, arrays and tensors, without pickle.


def pack(obj: Any, tensors: dict[str, torch.Tensor], path: str = "r") -> Any:
    """``obj`` as JSON, with its tensors and arrays moved into ``tensors`` under path keys."""
    if isinstance(obj, torch.Tensor):
        tensors[path] = obj.detach().contiguous().clone()
        return {"__tensor__": path}
    if isinstance(obj, np.ndarray):
        tensors[path] = torch.from_numpy(np.ascontiguousarray(obj).copy())
        return {"__ndarray__": path}
    if isinstance(obj, dict):
        return {"__dict__": [[k, pack(v, tensors, f"{path}.{k}")] for k, v in obj.items()]}
    if isinstance(obj, list | tuple):
        return [pack(v, tensors, f"{path}.{i}") for i, v in enumerate(obj)]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def unpack(obj: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(obj, dict):
        if "__tensor__" in obj:
            return tensors[obj["__tensor__"]]
        if "__ndarray__" in obj:
            return tensors[obj["__ndarray__"]].numpy()
        return {k: unpack(v, tensors) for k, v in obj["__dict__"]}
    if isinstance(obj, list):
        return [unpack(v, tensors) for v in obj]
    return obj


def env_state(state: State) -> dict[str, np.ndarray]:
    """The arrays of a batch of the core (the per-slot record split into its fields)."""
    out = {f"slots.{k}": state.slots[k].copy() for k in state.slots.dtype.names or ()}
    for f in fields(state):
        value = getattr(state, f.name)
        if isinstance(value, np.ndarray) and f.name not in ("slots", "move"):
            out[f.name] = value.copy()
    return out


def restore_env(state: State, saved: dict[str, np.ndarray]) -> None:
    """Overwrite a batch of the same shape with :func:`env_state`'s arrays."""
    for k, v in saved.items():
        if k.startswith("slots."):
            state.slots[k.removeprefix("slots.")] = v
        else:
            getattr(state, k)[...] = v


def save_resume(folder: Path, state: dict[str, Any]) -> None:
    tensors: dict[str, torch.Tensor] = {}
    meta = pack(state, tensors)
    atomic_write(folder / RESUME_TENSORS, lambda p: save_file(tensors, str(p)))
    atomic_write(folder / RESUME_JSON, lambda p: p.write_text(json.dumps(meta)))


def load_resume(folder: Path) -> dict[str, Any]:
    path = folder / RESUME_JSON
    if not path.is_file():
        raise ConfigError(f"{path}: no resume state (the run finished or never checkpointed)")
    try:
        meta = json.loads(path.read_text())
        tensors = load_file(str(folder / RESUME_TENSORS))
    except Exception as e:
        raise ConfigError(f"{path}: cannot read the resume state: {e}") from None
    return unpack(meta, tensors)


def remove_resume(folder: Path) -> None:
    for name in (RESUME_JSON, RESUME_TENSORS):
        (folder / name).unlink(missing_ok=True)
