"""Dataset ids, versions, seeds and where each dataset lives (cache, committed cards, mirror)."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from benchmark import shipped_folder
from benchmark.maps.layouts import LAYOUT_NAMES, VERSIONS, Layout, layout_key, load_layout

NAMESPACE = "recallgrid"
VERSION = 0  # of a dataset id without one; a dataset's version is its layout's (-v0, -v1)
EXPERTS = ("greedy", "optimal")
DEFAULT_EPISODES = 1_000
TRAIN_SEEDS = range(0, 1_000_000)  # map seeds of every dataset; evaluation sets never use them
EVAL_SEED_START = 1_000_000_000  # first map seed of the evaluation sets
REFERENCE_EPISODES = 100  # episodes behind the random policy's reference score
RANDOM_POLICY_SEED = 0
CHUNK_EPISODES = 1_000  # most episodes per unit of work (batched together)
# Threads of the optimal plans' search (compiled, without the GIL). One: the 2-core machine of
# the benchmark is shared with other work, where a second thread was measured to gain nothing
# (nor did overlapping the search or the Parquet writes with the rest on threads).
PLAN_THREADS = 1
TABLES = ("steps", "episodes")  # one folder of Parquet parts each, in the dataset's folder
# metadata.json's "storage" of the layout above; a dataset without it is of the old single-file
# layout (steps.parquet beside episodes.parquet), which is rebuilt rather than read.
STORAGE = "parquet-parts-v1"
CACHE_ENV = "RECALLGRID_CACHE"
URL_ENV = "RECALLGRID_DATASETS_URL"
# There is no default mirror: a mirror is flat, <base>/recallgrid-<layout>-<expert>-v0-<table>-
# part-NNNNN.parquet, beside a manifest of every asset's size and SHA-256 (see
# benchmark.datasets.mirror).
MANIFEST = "manifest.json"
# The committed cards and manifests: datasets/ in a checkout, benchmark.dataset_cards in a wheel.
CARDS_DIR = shipped_folder("benchmark.dataset_cards", "datasets")
PARQUET_COMPRESSION = "zstd"


class DatasetError(RuntimeError):
    """A dataset that cannot be built, found, read, downloaded or verified; the message says why."""


@dataclass(frozen=True)
class DatasetSpec:
    """What an id names: ``recallgrid/<layout>/<expert>-v<version>``."""

    layout: str
    expert: str
    version: int = VERSION

    @property
    def id(self) -> str:
        return f"{NAMESPACE}/{self.layout}/{self.expert}-v{self.version}"

    @property
    def layout_key(self) -> str:
        """The layout it plays: ``cross`` for ``recallgrid/cross/greedy-v0``, ``cross-v1`` for
        ``recallgrid/cross/greedy-v1``."""
        return layout_key(self.layout, self.version)

    @property
    def folder(self) -> Path:
        """The dataset's folder, relative to a cache or cards root."""
        return Path(self.layout) / f"{self.expert}-v{self.version}"

    def asset_name(self, file: str) -> str:
        """The release asset name of one of its files (``steps/part-00000.parquet`` is
        ``recallgrid-<layout>-<expert>-v0-steps-part-00000.parquet``)."""
        return f"{NAMESPACE}-{self.layout}-{self.expert}-v{self.version}-{file.replace('/', '-')}"


def part_name(table: str, index: int) -> str:
    """Part ``index`` of ``table`` in a dataset's folder, e.g. ``steps/part-00000.parquet``."""
    return f"{table}/part-{index:05d}.parquet"


def old_layout_message(folder: Path, dataset_id: str) -> str:
    """The one line telling the user to rebuild a dataset of the old single-file layout."""
    return (
        f"{folder}: a dataset in the old single-file layout (steps.parquet, episodes.parquet); "
        f"rebuild it: `recallgrid datasets build {dataset_id}` (or `get` / `download`)"
    )


DATASET_IDS = tuple(
    DatasetSpec(lay, ex, v).id for v in VERSIONS for lay in LAYOUT_NAMES for ex in EXPERTS
)


def parse_id(dataset_id: str) -> DatasetSpec:
    """The spec of ``dataset_id``, or ``DatasetError`` listing the known ids."""
    parts = dataset_id.split("/")
    if len(parts) == 3 and parts[0] == NAMESPACE and "-v" in parts[2]:
        expert, _, version = parts[2].rpartition("-v")
        spec = DatasetSpec(parts[1], expert, int(version) if version.isdigit() else -1)
        if spec.id in DATASET_IDS:
            return spec
    raise DatasetError(f"unknown dataset {dataset_id!r}; known: {', '.join(DATASET_IDS)}")


def resolve_ids(name: str) -> list[str]:
    """``all`` as every id, else the one id given (checked)."""
    return list(DATASET_IDS) if name == "all" else [parse_id(name).id]


def cache_root(cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The root of the datasets cache: ``cache_dir``, ``$RECALLGRID_CACHE`` or the user cache."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("recallgrid"))


def dataset_dir(dataset_id: str, cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """Where a dataset lives in the cache."""
    return cache_root(cache_dir) / "datasets" / parse_id(dataset_id).folder


@functools.cache
def layout_of(name: str) -> Layout:
    return load_layout(name)


def versions() -> dict[str, str]:
    from benchmark import __version__

    return {"recallgrid": __version__, "pyarrow": pa.__version__, "numpy": np.__version__}
