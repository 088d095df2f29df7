"""Loading a dataset: its tables (the Parquet parts joined in episode order) and its episodes and
steps as arrays, every observation key at every step."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from gymnasium import spaces

from benchmark.constants import NUM_ACTIONS
from benchmark.core.observation import observation_space
from benchmark.datasets.mirror import get, is_cached
from benchmark.datasets.spec import (
    STORAGE,
    TABLES,
    DatasetError,
    dataset_dir,
    layout_of,
    old_layout_message,
    parse_id,
)
from benchmark.datasets.store import observations_from_arrow, read_metadata, read_parquet
from benchmark.maps.layouts import Layout


@dataclass
class Episode:
    """One stored episode. Step ``k``: saw ``observations[k]``, did ``actions[k]``."""

    episode_id: int
    seed: int
    observations: dict[str, np.ndarray]  # key -> (L, ...)
    final_observation: dict[str, np.ndarray]  # key -> (...): after the last step
    actions: np.ndarray  # (L,) int64
    rewards: np.ndarray  # (L,) float64
    terminations: np.ndarray  # (L,) bool
    truncations: np.ndarray  # (L,) bool
    subgoals: np.ndarray  # (L,) int64
    picked: np.ndarray  # (L,) int64
    inventory: np.ndarray  # (L,) float64, after each step
    success: bool
    optimal_length: int

    def __len__(self) -> int:
        return len(self.actions)


@dataclass
class Dataset:
    """A loaded dataset: the two tables, its metadata, and an episode iterator."""

    id: str
    path: Path
    metadata: dict[str, Any]
    steps: pa.Table
    episodes: pa.Table
    _columns: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def layout(self) -> Layout:
        return layout_of(self.metadata["layout"])

    @cached_property
    def observation_space(self) -> spaces.Dict:
        return observation_space(self.layout)

    @property
    def action_space(self) -> spaces.Discrete:
        return spaces.Discrete(NUM_ACTIONS)

    def __len__(self) -> int:
        return self.episodes.num_rows

    def step_arrays(self) -> dict[str, Any]:
        """Every step column as numpy; ``observation`` as a dict of (S, ...) arrays with every
        key of the observation space, in its order (the keys fixed within an episode come from
        the episode table's ``constant_observation``, repeated over the episode's steps)."""
        if self._columns is None:
            cols: dict[str, Any] = {
                c: self.steps.column(c).to_numpy()
                for c in self.steps.column_names
                if c != "observation"
            }
            per_step = observations_from_arrow(
                self.steps.column("observation"), self.observation_space
            )
            constant = observations_from_arrow(
                self.episodes.column("constant_observation"), self.observation_space
            )
            row = cols["episode_id"]  # episode ids are the episode table's row numbers
            cols["observation"] = {
                k: per_step[k] if k in per_step else constant[k][row]
                for k in self.observation_space.spaces
            }
            self._columns = cols
        return self._columns

    def final_observations(self) -> dict[str, np.ndarray]:
        """Each episode's observation after its last step: (E, ...) arrays with every key of
        the observation space (``final_observation`` completed by ``constant_observation``)."""
        space = self.observation_space
        final = observations_from_arrow(self.episodes.column("final_observation"), space)
        constant = observations_from_arrow(self.episodes.column("constant_observation"), space)
        return {k: final[k] if k in final else constant[k] for k in space.spaces}

    def iter_episodes(self, indices: Sequence[int] | None = None) -> Iterator[Episode]:
        """The episodes, in order (or those of ``indices``)."""
        cols = self.step_arrays()
        lengths = self.episodes.column("length").to_numpy()
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        final = self.final_observations()
        seeds = self.episodes.column("seed").to_numpy()
        success = self.episodes.column("success").to_numpy()
        opt = self.episodes.column("optimal_length").to_numpy()
        for i in range(len(self)) if indices is None else indices:
            sl = slice(int(offsets[i]), int(offsets[i + 1]))
            yield Episode(
                episode_id=int(i),
                seed=int(seeds[i]),
                observations={k: v[sl] for k, v in cols["observation"].items()},
                final_observation={k: v[i] for k, v in final.items()},
                actions=cols["action"][sl],
                rewards=cols["reward"][sl],
                terminations=cols["terminated"][sl],
                truncations=cols["truncated"][sl],
                subgoals=cols["subgoal"][sl],
                picked=cols["picked"][sl],
                inventory=cols["inventory"][sl],
                success=bool(success[i]),
                optimal_length=int(opt[i]),
            )

    __iter__ = iter_episodes


def load(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    fetch: bool = False,
    base_url: str | None = None,
    download_missing: bool = False,
) -> Dataset:
    """The dataset from the cache; with ``fetch=True`` (``download_missing`` is its old name)
    one not there is got first as :func:`benchmark.datasets.get` does (from the configured
    mirror, else built and checked), saying which on stderr.

    Raises ``DatasetError`` naming the file when a file is missing, corrupt or truncated.
    """
    spec = parse_id(dataset_id)
    folder = dataset_dir(spec.id, cache_dir)
    if (fetch or download_missing) and not is_cached(folder):
        import sys

        print(get(spec.id, base_url, cache_dir, progress=True).message, file=sys.stderr)
    meta = read_dataset_metadata(folder, spec.id)
    tables = {}
    for table in TABLES:
        parts = []
        for name, entry in meta["files"].items():
            if not name.startswith(f"{table}/"):
                continue
            path = folder / name
            if path.is_file() and path.stat().st_size != entry["bytes"]:
                raise DatasetError(
                    f"{path}: {path.stat().st_size} bytes, metadata.json says "
                    f"{entry['bytes']} (truncated?); rebuild or download it again"
                )
            parts.append(read_parquet(path))
        tables[table] = pa.concat_tables(parts)
    return Dataset(spec.id, folder, meta, tables["steps"], tables["episodes"])


def read_dataset_metadata(folder: Path, dataset_id: str) -> dict[str, Any]:
    """The metadata.json of the dataset in ``folder``; ``DatasetError`` saying to rebuild one of
    the old single-file layout, or how to get one that is missing."""
    if (folder / "steps.parquet").is_file() and not (folder / "steps").is_dir():
        raise DatasetError(old_layout_message(folder, dataset_id))
    meta = read_metadata(folder)
    if meta.get("storage") != STORAGE:
        raise DatasetError(old_layout_message(folder, dataset_id))
    return meta
