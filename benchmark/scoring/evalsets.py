"""The fixed evaluation sets: 160 maps per layout, materialised, versioned and checksummed.

numpy does not promise its random streams across versions, so each set is committed as data
(``benchmark/data/evalsets/<layout>-v<N>.json``: every map with its hidden values and its
optimal plan) with its SHA-256 in ``SHA256SUMS``. The scorer refuses a set whose checksum
differs. Evaluation seeds are at or above ``EVAL_SEED_BASE`` (see :func:`eval_seeds`); training
data use seeds below it.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import json
import secrets
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmark.experts.optimal import optimal_plan
from benchmark.maps.generator import Map, generate_map
from benchmark.maps.layouts import BUILTIN_LAYOUTS, LAYOUT_NAMES, Layout, load_layout

EVAL_SEED_BASE = 1_000_000_000
EVAL_MAPS = 160
TRAIN_SEED_LIMIT = EVAL_SEED_BASE  # seeds [0, EVAL_SEED_BASE) are for training and datasets


class EvalSetError(RuntimeError):
    """A missing or tampered evaluation set."""


@dataclass(frozen=True)
class EvalSet:
    """One layout's evaluation maps with their optimal plan lengths."""

    name: str  # e.g. "maze-v0"
    layout: Layout
    maps: tuple[Map, ...]
    optimal_lengths: tuple[int, ...]
    sha256: str


def evalset_name(layout: str) -> str:
    """The evaluation set of a built-in layout key: ``cross-v0`` for ``cross``, ``cross-v1``
    for ``cross-v1``."""
    lay = load_layout(layout)
    return f"{lay.name}-v{lay.version}"


def eval_seeds(layout: Layout, n: int = EVAL_MAPS) -> list[int]:
    """The map seeds of a layout's evaluation set. In -v0 every layout plays seeds
    ``EVAL_SEED_BASE + i``, so that Maze and No Walls drew the same values and processes at
    every index; from -v1 on each layout has a stream of its own, ``EVAL_SEED_BASE +
    1,000,000 * (k + 1) + i`` with ``k`` its place in ``LAYOUT_NAMES``."""
    if layout.version == 0:
        return [EVAL_SEED_BASE + i for i in range(n)]
    base = EVAL_SEED_BASE + 1_000_000 * (LAYOUT_NAMES.index(layout.name) + 1)
    return [base + i for i in range(n)]


def data_dir() -> Path:
    """Where the committed evaluation sets live (inside the installed package)."""
    return Path(str(importlib.resources.files("benchmark") / "data" / "evalsets"))


def _maps_doc(layout_name: str, seeds: list[int], name: str, extra: dict) -> str:
    layout = load_layout(layout_name)
    layout_name = layout.key
    maps = []
    for i, seed in enumerate(seeds):
        m = generate_map(layout, seed)
        plan = optimal_plan(layout, m)
        maps.append(
            {
                "index": i,
                **m.to_dict(),
                "optimal_length": len(plan),
                "optimal_actions": plan.actions.tolist(),
            }
        )
    doc = {
        "name": name,
        "layout": layout_name,
        "layout_sha256": hashlib.sha256(str(layout).encode()).hexdigest(),
        **extra,
        "maps": maps,
    }
    return json.dumps(doc, indent=None, separators=(",", ":")) + "\n"


def build_evalset_text(layout_name: str, n: int = EVAL_MAPS) -> str:
    """The canonical JSON text of a layout's evaluation set, regenerated from its seeds."""
    seeds = eval_seeds(load_layout(layout_name), n)
    return _maps_doc(layout_name, seeds, evalset_name(layout_name), {"seed_base": seeds[0]})


# ---------------------------------------------------------------------------------------------
# Fresh sets: drawn at scoring time from a secret, committed to before the first episode.

FRESH = "fresh"
FRESH_TAG = "recallgrid-fresh-evalset-v0"


def new_secret() -> int:
    """A fresh set's secret: 128 bits from the operating system's generator."""
    return secrets.randbits(128)


def commitment(secret: int) -> str:
    """The SHA-256 published before a fresh set is played; the secret, revealed after, must
    hash to it."""
    return hashlib.sha256(f"{FRESH_TAG}:{secret}".encode()).hexdigest()


def fresh_seeds(secret: int, layout_name: str, n: int = EVAL_MAPS) -> list[int]:
    """The map seeds of a fresh set: each layout its own stream, all at or above the public
    sets' seeds' range end (never a training seed)."""
    k = BUILTIN_LAYOUTS.index(load_layout(layout_name).key)  # -v0's keep their streams
    out = []
    for i in range(n):
        state = np.random.SeedSequence(secret, spawn_key=(k, i)).generate_state(2, np.uint32)
        out.append(TRAIN_SEED_LIMIT + int((int(state[0]) << 32 | int(state[1])) % FRESH_SPAN))
    return out


FRESH_SPAN = 2**62  # fresh seeds are in [TRAIN_SEED_LIMIT, TRAIN_SEED_LIMIT + FRESH_SPAN)


def fresh_evalset(layout_name: str, secret: int, n: int = EVAL_MAPS) -> EvalSet:
    """The fresh evaluation set of ``secret`` for a layout (the same on any machine)."""
    text = _maps_doc(
        layout_name, fresh_seeds(secret, layout_name, n), f"{FRESH}-{evalset_name(layout_name)}", {}
    )
    return _parse(text.encode(), layout_name, Path(f"<fresh {layout_name}>"))


def read_manifest(directory: Path | None = None) -> dict[str, str]:
    """file name -> SHA-256 from ``SHA256SUMS``."""
    path = (directory or data_dir()) / "SHA256SUMS"
    if not path.exists():
        raise EvalSetError(f"{path}: missing checksum manifest")
    out = {}
    for ln, line in enumerate(path.read_text().splitlines(), start=1):
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64:
            raise EvalSetError(f"{path}:{ln}: expected '<sha256>  <file name>'")
        out[name] = digest
    return out


def write_evalsets(directory: Path | None = None, n: int = EVAL_MAPS) -> dict[str, str]:
    """Regenerate every evaluation set and its manifest; returns file name -> SHA-256."""
    directory = directory or data_dir()
    directory.mkdir(parents=True, exist_ok=True)
    sums = {}
    for layout in BUILTIN_LAYOUTS:
        text = build_evalset_text(layout, n)
        name = f"{evalset_name(layout)}.json"
        (directory / name).write_text(text)
        sums[name] = hashlib.sha256(text.encode()).hexdigest()
    (directory / "SHA256SUMS").write_text("".join(f"{d}  {k}\n" for k, d in sums.items()))
    return sums


def load_evalset(layout_name: str, directory: Path | None = None) -> EvalSet:
    """The committed evaluation set of a layout, after checking its SHA-256."""
    directory = directory or data_dir()
    name = f"{evalset_name(layout_name)}.json"
    path = directory / name
    if not path.exists():
        raise EvalSetError(f"{path}: no evaluation set for layout {layout_name!r}")
    raw = path.read_bytes()
    digest = hashlib.sha256(raw).hexdigest()
    expected = read_manifest(directory).get(name)
    if expected is None:
        raise EvalSetError(f"{path}: not listed in {directory / 'SHA256SUMS'}")
    if digest != expected:
        raise EvalSetError(
            f"{path}: SHA-256 {digest} does not match the manifest's {expected}; "
            "the evaluation set was modified. Restore it (git checkout) or regenerate it with "
            "`recallgrid evalsets build` if the change is intended, and bump the version."
        )
    return _parse(raw, layout_name, path)


def _parse(raw: bytes, layout_name: str, path: Path) -> EvalSet:
    doc = json.loads(raw)
    layout = load_layout(layout_name)
    if doc["layout_sha256"] != hashlib.sha256(str(layout).encode()).hexdigest():
        raise EvalSetError(f"{path}: built for another version of layouts/{layout_name}.txt")
    maps = tuple(Map.from_dict(m) for m in doc["maps"])
    return EvalSet(
        name=doc["name"],
        layout=layout,
        maps=maps,
        optimal_lengths=tuple(int(m["optimal_length"]) for m in doc["maps"]),
        sha256=hashlib.sha256(raw).hexdigest(),
    )
