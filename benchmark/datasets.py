"""Expert demonstration datasets: build, store, load, verify, download and export.

One dataset per built-in layout and expert, ``recallgrid/<layout>/<expert>-v0`` (experts:
``greedy``, ``optimal``). Episode ``i`` of a dataset plays the map of seed ``i``; dataset seeds
are always drawn from the *training* range ``0 .. 999_999`` (:data:`TRAIN_SEEDS`), disjoint from
the evaluation sets, whose seeds start at :data:`EVAL_SEED_START`.

A dataset is two Parquet files and a ``metadata.json`` in the cache
(``<cache>/datasets/<layout>/<expert>-v0/``; ``<cache>`` is the platformdirs user cache dir of
``recallgrid``, or ``$RECALLGRID_CACHE``):

- ``steps.parquet``: one row per step, ordered by (episode_id, step). Row ``k`` of an episode is:
  saw ``observation``, did ``action``, got ``reward``; ``inventory`` is after the step.
  The observation is a struct column with one field per :func:`observation_space` key that a
  step can change (:data:`STEP_KEYS`), each a (nested) fixed-size list with the space's dtype.
- ``episodes.parquet``: one row per episode, with its ``constant_observation`` (the keys fixed by
  the map, :data:`EPISODE_KEYS`: walls, item positions and types, histories, start, goal; stored
  once instead of at every step) and its ``final_observation`` (after the last step).

:meth:`Dataset.step_arrays`, :meth:`Dataset.iter_episodes` and the exports put the two parts
together: every key of the observation at every step.

``metadata.json`` (the committed copy lives in ``datasets/<layout>/<expert>-v0/``, next to its
generated ``README.md`` card) holds the spaces, the env spec, the seeds, the expert's scores,
reference min/max scores, versions, row counts, each file's SHA-256 and a *content* checksum per
file: SHA-256 over a canonical serialisation of the column values, so it does not change with
the Parquet writer's version. Heavy optional imports (pooch, requests, minari, mcap) stay inside
the functions that need them.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import importlib.resources
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from gymnasium import spaces

from benchmark.constants import NUM_ACTIONS, SUBGOAL_NONE
from benchmark.executor import get_executor
from benchmark.experts import greedy_choice, optimal_plan, optimal_plans
from benchmark.generator import Map, generate_map, generate_maps
from benchmark.layouts import LAYOUT_NAMES, Layout, load_layout
from benchmark.observation import OBS_KEYS, observation_space, observe
from benchmark.registration import env_id
from benchmark.rollout import BatchPolicy, Rollout, run_batch
from benchmark.rules import State, init_state, step

NAMESPACE = "recallgrid"
VERSION = 0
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
FILES = ("steps.parquet", "episodes.parquet")
CACHE_ENV = "RECALLGRID_CACHE"
URL_ENV = "RECALLGRID_DATASETS_URL"
# Release assets are flat: <base>/recallgrid-<layout>-<expert>-v0-<file>.
DEFAULT_BASE_URL = "https://github.com/recallgrid/recallgrid/releases/download/datasets-v0"
# The committed cards and manifests: datasets/ in a checkout, benchmark.dataset_cards in a wheel.
CARDS_DIR = Path(str(importlib.resources.files("benchmark.dataset_cards")))
PARQUET_COMPRESSION = "zstd"


class DatasetError(RuntimeError):
    """A dataset that cannot be built, found, read, downloaded or verified; the message says why."""


# --------------------------------------------------------------------------------------------
# Ids and paths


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
    def folder(self) -> Path:
        """The dataset's folder, relative to a cache or cards root."""
        return Path(self.layout) / f"{self.expert}-v{self.version}"

    def asset_name(self, file: str) -> str:
        """The release asset name of one of its files."""
        return f"{NAMESPACE}-{self.layout}-{self.expert}-v{self.version}-{file}"


DATASET_IDS = tuple(DatasetSpec(lay, ex).id for lay in LAYOUT_NAMES for ex in EXPERTS)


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


# --------------------------------------------------------------------------------------------
# Experts as batched policies


def greedy_policy(state: State) -> tuple[np.ndarray, np.ndarray]:
    """The greedy expert on a batch; its subgoal is the item it heads for."""
    return greedy_choice(state.layout, state.pos, state.item_cells, state.present)


class PlanPolicy:
    """Plays one fixed action list per slot (the optimal plans, or stored actions on replay).

    ``subgoals[b, k]`` is reported with the action of step ``k``; slots past their list play 0.
    """

    def __init__(self, actions: Sequence[np.ndarray], subgoals: Sequence[np.ndarray] | None = None):
        lengths = np.array([len(a) for a in actions], np.int64)
        width = int(lengths.max(initial=0)) + 1
        self.actions = np.zeros((len(actions), width), np.int64)
        self.subgoals = np.full((len(actions), width), SUBGOAL_NONE, np.int64)
        for b, a in enumerate(actions):
            self.actions[b, : len(a)] = a
            if subgoals is not None:
                self.subgoals[b, : len(a)] = subgoals[b]
        self._rows = np.arange(len(actions))
        self._width = width

    @classmethod
    def from_padded(
        cls, actions: np.ndarray, lengths: np.ndarray, subgoals: np.ndarray | None = None
    ) -> PlanPolicy:
        """The same policy from (B, W) arrays holding list ``b`` in ``[b, :lengths[b]]``."""
        width = int(np.max(lengths, initial=0)) + 1
        w = min(width, actions.shape[1])
        live = np.arange(w) < np.asarray(lengths)[:, None]
        self = cls.__new__(cls)
        self.actions = np.zeros((len(lengths), width), np.int64)
        self.actions[:, :w] = np.where(live, actions[:, :w], 0)
        self.subgoals = np.full((len(lengths), width), SUBGOAL_NONE, np.int64)
        if subgoals is not None:
            self.subgoals[:, :w] = np.where(live, subgoals[:, :w], SUBGOAL_NONE)
        self._rows = np.arange(len(lengths))
        self._width = width
        return self

    def __call__(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        k = np.minimum(state.steps, self._width - 1)
        return self.actions[self._rows, k], self.subgoals[self._rows, k]


def plan_subgoals(picks: np.ndarray) -> np.ndarray:
    """The optimal expert's subgoal at each step: the next item its plan picks up (as
    :meth:`benchmark.experts.OptimalExpert.subgoal` reports it)."""
    out = np.full(len(picks), SUBGOAL_NONE, np.int64)
    nxt = SUBGOAL_NONE
    for k in range(len(picks) - 1, -1, -1):
        if picks[k] >= 0:
            nxt = int(picks[k])
        out[k] = nxt
    return out


def random_policy(
    seed: int = RANDOM_POLICY_SEED,
) -> Callable[[State], tuple[np.ndarray, np.ndarray]]:
    """Uniform random actions (recall included), the reference for the minimum score."""
    rng = np.random.Generator(np.random.PCG64(seed))

    def policy(state: State) -> tuple[np.ndarray, np.ndarray]:
        b = state.batch_size
        return rng.integers(NUM_ACTIONS, size=b), np.full(b, SUBGOAL_NONE, np.int64)

    return policy


# --------------------------------------------------------------------------------------------
# Arrow conversion


def _arrow_type(space: spaces.Space) -> pa.DataType:
    t = pa.from_numpy_dtype(space.dtype)
    for n in reversed(space.shape or ()):
        t = pa.list_(t, n)
    return t


def observation_type(obs_space: spaces.Dict, keys: Sequence[str] | None = None) -> pa.StructType:
    """The Arrow type of one observation (or of its ``keys``): a struct of nested fixed-size
    lists."""
    keys = list(obs_space.spaces) if keys is None else keys
    return pa.struct([(k, _arrow_type(obs_space[k])) for k in keys])


def _to_arrow(values: np.ndarray, space: spaces.Space) -> pa.Array:
    arr: pa.Array = pa.array(np.ascontiguousarray(values, space.dtype).reshape(-1))
    for n in reversed(space.shape or ()):
        arr = pa.FixedSizeListArray.from_arrays(arr, n)
    return arr


def observations_to_arrow(
    obs: dict[str, np.ndarray], obs_space: spaces.Dict, keys: Sequence[str] | None = None
) -> pa.StructArray:
    """(S, ...) observation arrays (all keys of the space, or ``keys``) as one struct array of
    S rows."""
    keys = list(obs_space.spaces) if keys is None else list(keys)
    return pa.StructArray.from_arrays([_to_arrow(obs[k], obs_space[k]) for k in keys], names=keys)


def _leaf_values(arr: pa.Array | pa.ChunkedArray) -> pa.Array:
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    while pa.types.is_fixed_size_list(arr.type):
        arr = arr.flatten()
    return arr


def observations_from_arrow(
    column: pa.Array | pa.ChunkedArray, obs_space: spaces.Dict
) -> dict[str, np.ndarray]:
    """A struct column back as (S, ...) arrays with the space's dtypes, one per field of the
    struct (all keys of the space, or some of them)."""
    if isinstance(column, pa.ChunkedArray):
        column = column.combine_chunks()
    n = len(column)
    out = {}
    for f in column.type:
        s = obs_space[f.name]
        leaf = _leaf_values(column.field(f.name))
        out[f.name] = (
            leaf.to_numpy(zero_copy_only=False)
            .astype(s.dtype, copy=False)
            .reshape(n, *(s.shape or ()))
        )
    return out


def _type_name(t: pa.DataType) -> str:
    """A type's description that we control (pyarrow's own ``str`` has changed over versions)."""
    if pa.types.is_fixed_size_list(t):
        return f"fixed_size_list[{t.list_size}]<{_type_name(t.value_type)}>"
    if pa.types.is_struct(t):
        return "struct<" + ",".join(f"{f.name}:{_type_name(f.type)}" for f in t) + ">"
    if pa.types.is_boolean(t):
        return "bool"
    if pa.types.is_integer(t) or pa.types.is_floating(t):
        return np.dtype(t.to_pandas_dtype()).name
    raise TypeError(f"no canonical form for Arrow type {t}")


def _hash_column(h: Any, name: str, arr: pa.Array) -> None:
    if arr.null_count:
        raise DatasetError(f"column {name!r} has nulls; datasets have none")
    h.update(f"{name}:{_type_name(arr.type)}:{len(arr)}\n".encode())
    if pa.types.is_struct(arr.type):
        for i, f in enumerate(arr.type):
            _hash_column(h, f"{name}.{f.name}", arr.field(i))
        return
    values = _leaf_values(arr).to_numpy(zero_copy_only=False)
    if values.dtype == np.bool_:
        values = values.view(np.uint8)  # the same bytes as astype(uint8), without a copy
    h.update(np.ascontiguousarray(values.astype(values.dtype.newbyteorder("<"), copy=False)).data)


def content_checksum(table: pa.Table) -> str:
    """SHA-256 over the column names, our own type names and the little-endian column values.

    It depends only on the data, never on how Parquet encoded it.
    """
    h = hashlib.sha256()
    for name in table.column_names:
        col = table.column(name)
        col = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
        _hash_column(h, name, col)
    return "sha256:" + h.hexdigest()


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, as ``sha256:<hex>``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _dictionary_columns(schema: pa.Schema) -> list[str]:
    """Parquet leaf paths worth a dictionary: the integer ones (values repeat a lot; floats
    rarely do and their dictionaries cost more time than they save space), but for the bytes
    of a table of steps (the 0/1 MultiBinary fields, which zstd squeezes nearly as well without,
    at less cost)."""
    per_step = "step" in schema.names
    out = []

    def walk(path: str, t: pa.DataType) -> None:
        if pa.types.is_struct(t):
            for f in t:
                walk(f"{path}.{f.name}", f.type)
        elif pa.types.is_fixed_size_list(t):
            walk(f"{path}.list.element", t.value_type)
        elif pa.types.is_integer(t) and not (per_step and t.bit_width == 8):
            out.append(path)

    for f in schema:
        walk(f.name, f.type)
    return out


def _parquet_writer(path: Path, schema: pa.Schema) -> pq.ParquetWriter:
    return pq.ParquetWriter(
        path,
        schema,
        compression=PARQUET_COMPRESSION,
        use_dictionary=_dictionary_columns(schema),
        write_statistics=False,
    )


def _write_parquet(table: pa.Table, path: Path) -> None:
    def write(tmp: Path) -> None:
        with _parquet_writer(tmp, table.schema) as w:
            w.write_table(table)

    _atomic_write(path, write)


def _write_text(text: str, path: Path) -> None:
    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    _atomic_write(path, write)


def read_parquet(path: Path) -> pa.Table:
    """A Parquet file as a table, or ``DatasetError`` naming the file if it is missing or bad."""
    if not path.is_file():
        raise DatasetError(f"{path}: file missing")
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as e:
        raise DatasetError(
            f"{path}: not a readable Parquet file (corrupt or truncated?): {e}. "
            "Rebuild or download the dataset again."
        ) from e


# --------------------------------------------------------------------------------------------
# Building


# The observation keys a step row holds (the ones a step can change) and the ones the episode
# row holds (fixed by the map, stored once per episode and repeated over its steps on loading),
# each in the observation space's order (gymnasium sorts the keys of a Dict space).
STEP_KEYS = ("inventory", "items_present", "known_types", "known_values", "position", "steps")
EPISODE_KEYS = ("goal", "history", "item_positions", "item_types", "start", "walls")
if sorted(STEP_KEYS + EPISODE_KEYS) != sorted(OBS_KEYS):
    raise ImportError("STEP_KEYS and EPISODE_KEYS must split benchmark.observation.OBS_KEYS")


@dataclass
class _Play:
    """Every step of a batch of episodes, flat in (episode, step) order, as ``Rollout`` has it,
    with the observation split into ``STEP_KEYS`` per step and ``EPISODE_KEYS`` per episode."""

    columns: dict[str, np.ndarray]  # step, action, subgoal, reward, terminated, ... (S,)
    observations: dict[str, np.ndarray]  # STEP_KEYS -> (S, ...): seen before acting
    constant: dict[str, np.ndarray]  # EPISODE_KEYS -> (B, ...)
    final_observation: dict[str, np.ndarray]  # STEP_KEYS -> (B, ...): after the last step
    final: State

    @property
    def lengths(self) -> np.ndarray:
        return self.final.steps.copy()

    @property
    def returns(self) -> np.ndarray:
        """Summed rewards per episode, added in step order (as ``Rollout.returns``)."""
        episode = np.repeat(np.arange(self.final.batch_size), self.final.steps)
        return np.bincount(episode, weights=self.columns["reward"], minlength=self.final.batch_size)


def _play(state: State, policy: BatchPolicy) -> _Play:
    """``run_batch(..., with_observations=True)`` from ``state``, keeping per step only the
    observation keys that a step can change (checked: the others end as they began).

    The greedy expert is asked about the live slots only (its choice is slot by slot).
    """
    layout = state.layout
    first = observe(state)
    parts: list[tuple[np.ndarray, ...]] = []
    obs_parts: list[list[np.ndarray]] = []
    actions = np.zeros(state.batch_size, np.int64)  # a finished slot's action is not read
    while True:
        live = np.flatnonzero(~state.done)
        if not len(live):
            break
        obs = observe(state, live)
        obs_parts.append([obs[k] for k in STEP_KEYS])
        steps_before = state.steps[live]
        if policy is greedy_policy:
            acts, subgoals = greedy_choice(
                layout, state.pos[live], state.item_cells[live], state.present[live]
            )
            actions[live] = acts
        else:
            chosen, every_subgoal = policy(state)
            actions = np.asarray(chosen, np.int64)
            acts, subgoals = actions[live], np.asarray(every_subgoal, np.int64)[live]
        t = step(state, actions)[live]
        parts.append((live, steps_before, acts, subgoals, t, state.inventory[live]))
    lengths = state.steps
    offsets = np.cumsum(lengths) - lengths
    dest = np.concatenate([offsets[p[0]] + p[1] for p in parts])  # row of each step recorded
    source = np.empty_like(dest)
    source[dest] = np.arange(len(dest))  # step recorded at each row

    def gather(i: int, chunks: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
        return np.take(np.concatenate([c[i] for c in chunks]), source, axis=0)

    trans = gather(4, parts)
    columns = {
        "step": gather(1, parts),
        "action": gather(2, parts),
        "subgoal": gather(3, parts),
        **{f: np.ascontiguousarray(trans[f]) for f in ("reward", "terminated", "truncated")},
        "picked": np.ascontiguousarray(trans["picked"]),
        "inventory": gather(5, parts),
    }
    observations = {k: gather(i, obs_parts) for i, k in enumerate(STEP_KEYS)}
    final = observe(state)
    for k in EPISODE_KEYS:
        if not np.array_equal(first[k], final[k]):
            raise DatasetError(f"observation key {k!r} changed during an episode")
    return _Play(
        columns,
        observations,
        {k: first[k] for k in EPISODE_KEYS},
        {k: final[k] for k in STEP_KEYS},
        state,
    )


def _returns(state: State, policy: BatchPolicy) -> np.ndarray:
    """Each episode's summed rewards from ``state`` under ``policy``: ``run_batch(...).returns``
    (the rewards added in step order) without keeping the steps."""
    returns = np.zeros(state.batch_size)
    while not state.done.all():
        actions, _ = policy(state)
        returns += step(state, np.asarray(actions, np.int64))["reward"]  # + 0.0 once done
    return returns


def _tables(
    obs_space: spaces.Dict, play: _Play, seeds: np.ndarray, optimal_lengths: np.ndarray
) -> tuple[pa.Table, pa.Table]:
    seeds = np.asarray(seeds, np.int64)
    lengths = play.lengths
    episode = np.repeat(np.arange(len(seeds), dtype=np.int64), lengths)
    c = play.columns
    steps = pa.table(
        {
            "episode_id": episode,  # rebased by the caller
            "map_seed": seeds[episode],
            "step": c["step"],
            "observation": observations_to_arrow(play.observations, obs_space, STEP_KEYS),
            "action": c["action"],
            "reward": c["reward"],
            "terminated": c["terminated"],
            "truncated": c["truncated"],
            "subgoal": c["subgoal"],
            "picked": c["picked"],
            "inventory": c["inventory"],
        }
    )
    final = play.final
    episodes = pa.table(
        {
            "episode_id": np.arange(len(seeds), dtype=np.int64),
            "seed": seeds,
            "length": lengths,
            "return": play.returns,
            "success": final.inventory >= final.layout.goal_score,
            "recalls": final.recalls.copy(),
            "optimal_length": np.asarray(optimal_lengths, np.int64),
            "constant_observation": observations_to_arrow(play.constant, obs_space, EPISODE_KEYS),
            "final_observation": observations_to_arrow(
                play.final_observation, obs_space, STEP_KEYS
            ),
        }
    )
    return steps, episodes


def _episode_tables(
    layout: Layout, expert: str, seeds: np.ndarray, reference: int = 0
) -> tuple[pa.Table, pa.Table, np.ndarray, float | None]:
    """(steps, episodes, optimal returns, reference min score) of the expert on ``seeds``, one
    chunk of work; the reference score is played on the first ``reference`` maps (0: not)."""
    maps = generate_maps(layout, seeds)
    plans = optimal_plans(layout, maps, PLAN_THREADS)
    state = init_state(layout, maps)
    if expert == "optimal":
        play = _play(state, PlanPolicy.from_padded(plans.actions, plans.lengths, plans.subgoals))
        optimal_returns = play.returns
    else:
        fresh = state.copy()
        play = _play(state, greedy_policy)
        optimal_returns = _returns(fresh, PlanPolicy.from_padded(plans.actions, plans.lengths))
    ref_min = reference_min_score(layout, reference, maps[:reference]) if reference else None
    steps, episodes = _tables(observation_space(layout), play, seeds, plans.lengths)
    return steps, episodes, optimal_returns, ref_min


@functools.cache
def _layout(name: str) -> Layout:
    return load_layout(name)


def _build_chunk(
    job: tuple[str, str, int, int, int],
) -> tuple[pa.Table, pa.Table, np.ndarray, float | None]:
    layout_name, expert, first, count, reference = job
    seeds = np.arange(first, first + count)
    return _episode_tables(_layout(layout_name), expert, seeds, reference)


def _rebase(table: pa.Table, offset: int) -> pa.Table:
    if offset == 0:
        return table
    i = table.column_names.index("episode_id")
    ids = pa.array(table.column(i).to_numpy() + offset)
    return table.set_column(i, "episode_id", ids)


def serialise_space(space: spaces.Space) -> dict[str, Any]:
    """A JSON-ready description of a space (the Dict, Box, MultiBinary and Discrete we use)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: serialise_space(s) for k, s in space.spaces.items()}}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "dtype": str(space.dtype)}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "shape": list(space.shape), "dtype": str(space.dtype)}
    if isinstance(space, spaces.Box):

        def bound(a: np.ndarray) -> Any:
            # JSON has no infinity: write it as the string "inf" / "-inf".
            return np.where(np.isinf(a), np.where(a > 0, "inf", "-inf"), a.astype(object)).tolist()

        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": bound(space.low),
            "high": bound(space.high),
        }
    raise TypeError(f"cannot serialise {space!r}")


def _versions() -> dict[str, str]:
    from benchmark import __version__

    return {"recallgrid": __version__, "pyarrow": pa.__version__, "numpy": np.__version__}


def _scores(episodes: pa.Table) -> dict[str, float]:
    return {
        "success_rate": float(np.mean(episodes.column("success").to_numpy())),
        "mean_return": float(np.mean(episodes.column("return").to_numpy())),
        "mean_length": float(np.mean(episodes.column("length").to_numpy())),
        "mean_recalls": float(np.mean(episodes.column("recalls").to_numpy())),
    }


def reference_min_score(layout: Layout, episodes: int, maps: Sequence[Map] | None = None) -> float:
    """Mean return of the uniform random policy on the first ``min(episodes, 100)`` seeds (whose
    maps may be given)."""
    n = max(1, min(episodes, REFERENCE_EPISODES))
    if maps is None or [m.seed for m in maps] != list(range(n)):
        maps = generate_maps(layout, range(n))
    return float(_returns(init_state(layout, maps), random_policy()).mean())


def _chunks(episodes: int, workers: int | None) -> list[tuple[int, int]]:
    """(first episode, count) of each unit of work: one batch up to CHUNK_EPISODES, split
    evenly over several workers."""
    n = workers if workers is not None else (os.cpu_count() or 1)
    size = CHUNK_EPISODES if n <= 1 else max(1, min(CHUNK_EPISODES, -(-episodes // n)))
    return [(first, min(size, episodes - first)) for first in range(0, episodes, size)]


def build(
    dataset_id: str,
    episodes: int = DEFAULT_EPISODES,
    cache_dir: str | os.PathLike[str] | None = None,
    workers: int | None = 1,
    progress: bool = False,
) -> Path:
    """Build a dataset into the cache (deterministically); returns its folder.

    The files are the same bytes whatever the chunks and workers: the chunks are joined before
    anything is written.
    """
    spec = parse_id(dataset_id)
    if not 1 <= episodes <= len(TRAIN_SEEDS):
        raise DatasetError(f"episodes must be in 1..{len(TRAIN_SEEDS)}, got {episodes}")
    layout = _layout(spec.layout)
    chunks = _chunks(episodes, workers)
    reference = max(1, min(episodes, REFERENCE_EPISODES))  # maps of the random policy's score
    jobs = [
        (
            spec.layout,
            spec.expert,
            first,
            count,
            reference if first == 0 and count >= reference else 0,
        )
        for first, count in chunks
    ]
    desc = f"building {spec.id}" if progress else None
    out = dataset_dir(spec.id, cache_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metadata.json").unlink(missing_ok=True)  # written last: marks a complete dataset
    step_parts, episode_parts, optimal_returns = [], [], []
    ref_min = None
    executor = get_executor(workers if len(jobs) > 1 else 1)
    try:
        results = executor.map(_build_chunk, jobs, desc=desc)
        for (first, _), (steps, eps, opt, ref) in zip(chunks, results, strict=True):
            step_parts.append(_rebase(steps, first))
            episode_parts.append(_rebase(eps, first))
            optimal_returns.append(opt)
            ref_min = ref if ref is not None else ref_min
    finally:
        executor.close()
    tables = {
        "steps.parquet": pa.concat_tables(step_parts).combine_chunks(),
        "episodes.parquet": pa.concat_tables(episode_parts).combine_chunks(),
    }
    files = {name: _write_file(t, out / name) for name, t in tables.items()}
    if ref_min is None:  # the first chunk was too small to hold the reference maps
        ref_min = reference_min_score(layout, episodes)
    eps = tables["episodes.parquet"]
    meta = _metadata(spec, layout, eps, np.concatenate(optimal_returns), ref_min, files)
    _write_text(json.dumps(meta, indent=2) + "\n", out / "metadata.json")
    _write_text(render_card(meta), out / "README.md")
    return out


def _write_file(table: pa.Table, path: Path) -> dict[str, Any]:
    """Write one Parquet file atomically; its entry of ``metadata.json``'s ``files``."""
    _write_parquet(table, path)
    return {
        "rows": table.num_rows,
        "bytes": path.stat().st_size,
        "sha256": file_sha256(path),
        "content_sha256": content_checksum(table),
        "columns": {c: _type_name(table.schema.field(c).type) for c in table.column_names},
    }


def _metadata(
    spec: DatasetSpec,
    layout: Layout,
    eps: pa.Table,
    optimal_returns: np.ndarray,
    ref_min_score: float,
    files: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    n = eps.num_rows
    return {
        "dataset_id": spec.id,
        "dataset_version": spec.version,
        "layout": spec.layout,
        "layout_version": layout.version,
        "expert": spec.expert,
        "privileged_expert": spec.expert == "optimal",
        "env_spec": {"id": env_id(spec.layout), "kwargs": {"layout": spec.layout}},
        "seeds": {
            "first": 0,
            "count": n,
            "rule": "episode i plays the map of seed i",
            "training_range": [TRAIN_SEEDS.start, TRAIN_SEEDS.stop - 1],
            "evaluation_seeds_from": EVAL_SEED_START,
        },
        "total_episodes": n,
        "total_steps": files["steps.parquet"]["rows"],
        "scores": _scores(eps),
        "ref_min_score": ref_min_score,
        "ref_max_score": float(optimal_returns.mean()),
        "reference": {
            "min": f"uniform random policy, seed {RANDOM_POLICY_SEED}, "
            f"first {min(n, REFERENCE_EPISODES)} seeds",
            "max": "optimal expert, every dataset seed",
        },
        "observation_space": serialise_space(observation_space(layout)),
        "observation_storage": {
            "steps.parquet:observation": list(STEP_KEYS),
            "episodes.parquet:constant_observation": list(EPISODE_KEYS),
            "episodes.parquet:final_observation": list(STEP_KEYS),
        },
        "action_space": serialise_space(spaces.Discrete(NUM_ACTIONS)),
        "files": files,
        "versions": _versions(),
    }


# --------------------------------------------------------------------------------------------
# The card


_COLUMN_DOCS = {
    "episode_id": "episode index in the dataset, from 0",
    "map_seed": "map seed of the episode (`generate_map(layout, seed)`)",
    "step": "step index within the episode, from 0",
    "observation": "what the agent saw before acting: the observation-space keys that a step "
    "can change (the others are the episode's `constant_observation`)",
    "action": "0-3 up/down/left/right, 4 recall",
    "reward": "reward of the step (paper, section 3.1)",
    "terminated": "the step reached the goal score",
    "truncated": "the step reached the horizon without the goal",
    "subgoal": "the expert's subgoal: the item index it heads for (-2: none)",
    "picked": "item index picked up by the step, -1 for none",
    "inventory": "inventory after the step",
    "seed": "map seed",
    "length": "steps, recalls included",
    "return": "sum of rewards",
    "success": "goal score reached",
    "recalls": "recall actions taken",
    "optimal_length": "length of the exact shortest plan of the map",
    "constant_observation": "the observation-space keys fixed by the map, the same at every "
    "step of the episode",
    "final_observation": "the observation after the last step (the keys of `observation`; the "
    "others are `constant_observation`)",
}


def render_card(meta: dict[str, Any]) -> str:
    """The dataset card (README.md), generated from ``metadata.json`` alone."""
    s = meta["scores"]
    expert_doc = {
        "greedy": "the greedy expert: heads by a shortest route for the nearest item still on "
        "the board and never recalls (it reads only what the agent sees)",
        "optimal": "the optimal expert: follows the exact shortest plan to the goal score, "
        "computed from the map's hidden values (privileged: a reference, not an agent)",
    }[meta["expert"]]
    lines = [
        f"# {meta['dataset_id']}",
        "",
        f"Demonstrations of {expert_doc}, on the `{meta['layout']}` layout "
        f"(gymnasium id `{meta['env_spec']['id']}`).",
        "",
        "Generated by `recallgrid datasets build "
        f"{meta['dataset_id']} --episodes {meta['total_episodes']} --write-cards` "
        "from `metadata.json`; do not edit by hand.",
        "",
        "## How it was built",
        "",
        f"Episode *i* plays the map of seed *i*, for *i* in 0 .. {meta['total_episodes'] - 1}; "
        f"dataset seeds come from the training range {meta['seeds']['training_range'][0]:,} .. "
        f"{meta['seeds']['training_range'][1]:,}, disjoint from the evaluation sets (seeds from "
        f"{meta['seeds']['evaluation_seeds_from']:,}). The expert plays every map to its end "
        "through the batched rules core (`benchmark.rules.step`); the build is deterministic and "
        "`recallgrid datasets verify` replays every episode and checks it exactly.",
        "",
        "## Sizes",
        "",
        "| file | rows | bytes | content checksum |",
        "|---|---:|---:|---|",
    ]
    for name, f in meta["files"].items():
        lines.append(
            f"| `{name}` | {f['rows']:,} | {f['bytes']:,} | `{f['content_sha256'][:19]}…` |"
        )
    lines += [
        "",
        "## Expert scores",
        "",
        "| success rate | mean return | mean length | recalls / episode |",
        "|---:|---:|---:|---:|",
        f"| {s['success_rate']:.3f} | {s['mean_return']:.2f} | {s['mean_length']:.2f} "
        f"| {s['mean_recalls']:.3f} |",
        "",
        f"Reference scores for `minari.get_normalized_score`: min {meta['ref_min_score']:.2f} "
        f"({meta['reference']['min']}), max {meta['ref_max_score']:.2f} "
        f"({meta['reference']['max']}).",
        "",
        "## Schema",
    ]
    for name, f in meta["files"].items():
        lines += ["", f"`{name}`:", "", "| column | type | meaning |", "|---|---|---|"]
        for col, t in f["columns"].items():
            lines.append(f"| `{col}` | `{t}` | {_COLUMN_DOCS.get(col, '')} |")
    obs = meta["observation_space"]["spaces"]
    stored = {
        key: f"`{column.split(':')[1]}`"
        for column, keys in meta["observation_storage"].items()
        if not column.endswith("final_observation")
        for key in keys
    }
    lines += [
        "",
        "Observation fields, as in `benchmark.observation.observation_space`. Each is stored "
        "once: per step (`steps.parquet` `observation`) if a step can change it, else per "
        "episode (`episodes.parquet` `constant_observation`). `Dataset.step_arrays()`, "
        "`iter_episodes()` and the exports give every field at every step.",
        "",
        "| key | space | shape | dtype | stored in |",
        "|---|---|---|---|---|",
    ]
    for k, sp in obs.items():
        lines.append(
            f"| `{k}` | {sp['type']} | {tuple(sp['shape'])} | {sp['dtype']} | {stored[k]} |"
        )
    lines += [
        "",
        "## Use",
        "",
        "```python",
        "from benchmark import datasets",
        f'ds = datasets.load("{meta["dataset_id"]}")',
        "ds.steps, ds.episodes  # pyarrow Tables, as stored",
        'ds.step_arrays()["observation"]  # every key, (steps, ...) arrays',
        "for episode in ds.iter_episodes(): ...",
        "```",
        "",
        "```sql",
        "-- DuckDB reads the files as they are",
        "SELECT action, count(*) FROM 'steps.parquet' GROUP BY action;",
        "-- every observation field of every step",
        "SELECT s.episode_id, s.step, s.observation, e.constant_observation, s.action",
        "FROM 'steps.parquet' s JOIN 'episodes.parquet' e USING (episode_id);",
        "```",
        "",
        "## Versions",
        "",
        ", ".join(f"{k} {v}" for k, v in meta["versions"].items())
        + f"; dataset v{meta['dataset_version']}, layout v{meta['layout_version']}.",
        "",
    ]
    return "\n".join(lines)


def write_cards(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """Copy a built dataset's metadata.json and card into the committed cards folder."""
    spec = parse_id(dataset_id)
    meta = _read_metadata(dataset_dir(spec.id, cache_dir))
    out = Path(cards_dir or CARDS_DIR) / spec.folder
    _write_text(json.dumps(meta, indent=2) + "\n", out / "metadata.json")
    _write_text(render_card(meta), out / "README.md")
    _write_text(
        render_index(Path(cards_dir or CARDS_DIR)), Path(cards_dir or CARDS_DIR) / "README.md"
    )
    return out


def render_index(cards_dir: Path) -> str:
    """datasets/README.md: every dataset with its sizes and expert scores."""
    lines = [
        "# RecallGrid expert datasets",
        "",
        "One dataset per layout and expert, `recallgrid/<layout>/<expert>-v0`, each in "
        "`<layout>/<expert>-v0/` here with its generated card (`README.md`) and `metadata.json`. "
        "The Parquet files are not committed: `recallgrid datasets build ID|all` makes them "
        "(deterministically) and `recallgrid datasets download ID|all` fetches the released "
        f"ones from `{DEFAULT_BASE_URL}` (override with `--base-url` or `${URL_ENV}`), "
        "checked against the SHA-256 in `metadata.json`. They live in the cache "
        "(platformdirs user cache dir of `recallgrid`, or `$RECALLGRID_CACHE`) under "
        "`datasets/<layout>/<expert>-v0/`.",
        "",
        f"Dataset seeds come from the training range {TRAIN_SEEDS.start:,} .. "
        f"{TRAIN_SEEDS.stop - 1:,}; evaluation sets use seeds from {EVAL_SEED_START:,}.",
        "",
        "| id | episodes | steps | success rate | mean return | mean length |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for did in DATASET_IDS:
        path = cards_dir / parse_id(did).folder / "metadata.json"
        if not path.is_file():
            lines.append(f"| `{did}` | – | – | – | – | – |")
            continue
        m = json.loads(path.read_text())
        s = m["scores"]
        link = f"[`{did}`]({parse_id(did).folder.as_posix()}/README.md)"
        lines.append(
            f"| {link} | {m['total_episodes']:,} | {m['total_steps']:,} | "
            f"{s['success_rate']:.3f} | {s['mean_return']:.2f} | {s['mean_length']:.2f} |"
        )
    lines += [
        "",
        "Regenerate with `recallgrid datasets build all --write-cards` (1,000 episodes each).",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Loading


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
        return _layout(self.metadata["layout"])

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


def _read_metadata(folder: Path) -> dict[str, Any]:
    path = folder / "metadata.json"
    if not path.is_file():
        raise DatasetError(
            f"{folder}: no dataset here (metadata.json missing); "
            "run `recallgrid datasets build ID` or `recallgrid datasets download ID`"
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path}: not valid JSON: {e}") from e


def load(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    download_missing: bool = False,
    base_url: str | None = None,
) -> Dataset:
    """The dataset from the cache (``download_missing=True`` fetches it first if absent).

    Raises ``DatasetError`` naming the file when a file is missing, corrupt or truncated.
    """
    spec = parse_id(dataset_id)
    folder = dataset_dir(spec.id, cache_dir)
    if download_missing and not (folder / "metadata.json").is_file():
        download(spec.id, base_url=base_url, cache_dir=cache_dir, progress=True)
    meta = _read_metadata(folder)
    tables = {}
    for name in FILES:
        path = folder / name
        if path.is_file() and path.stat().st_size != meta["files"][name]["bytes"]:
            raise DatasetError(
                f"{path}: {path.stat().st_size} bytes, metadata.json says "
                f"{meta['files'][name]['bytes']} (truncated?); rebuild or download it again"
            )
        tables[name] = read_parquet(path)
    return Dataset(spec.id, folder, meta, tables["steps.parquet"], tables["episodes.parquet"])


# --------------------------------------------------------------------------------------------
# Verification


@dataclass
class VerifyReport:
    """What ``verify`` checked and what it found wrong (an empty ``problems`` is a pass)."""

    dataset_id: str
    checks: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def replay(ds: Dataset) -> Rollout:
    """Every stored (seed, action list) replayed through the rules core, with observations."""
    layout = ds.layout
    maps = [generate_map(layout, int(s)) for s in ds.episodes.column("seed").to_numpy()]
    cols = ds.step_arrays()
    offsets = np.concatenate([[0], np.cumsum(ds.episodes.column("length").to_numpy())])
    actions = [cols["action"][offsets[i] : offsets[i + 1]] for i in range(len(ds))]
    return run_batch(layout, maps, PlanPolicy(actions), with_observations=True)


def _expert_actions(ds: Dataset, maps: list[Map]) -> tuple[np.ndarray, np.ndarray]:
    layout = ds.layout
    if ds.metadata["expert"] == "optimal":
        plans = [optimal_plan(layout, m) for m in maps]
        pol: Callable[[State], tuple[np.ndarray, np.ndarray]] = PlanPolicy(
            [p.actions for p in plans], [plan_subgoals(p.picks) for p in plans]
        )
    else:
        pol = greedy_policy
    r = run_batch(layout, maps, pol)
    return r.action, r.subgoal


def verify(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
) -> VerifyReport:
    """Recompute every checksum and replay every episode; report what differs."""
    spec = parse_id(dataset_id)
    rep = VerifyReport(spec.id)
    try:
        ds = load(spec.id, cache_dir)
    except DatasetError as e:
        rep.problems.append(str(e))
        return rep
    ref_path = Path(cards_dir or CARDS_DIR) / spec.folder / "metadata.json"
    ref = json.loads(ref_path.read_text()) if ref_path.is_file() else None
    if ref is not None and ref["total_episodes"] != ds.metadata["total_episodes"]:
        ref = None  # a build of another size: nothing to compare its content with
    tables = {"steps.parquet": ds.steps, "episodes.parquet": ds.episodes}
    for name, table in tables.items():
        f = ds.metadata["files"][name]
        path = ds.path / name
        got = file_sha256(path)
        if got != f["sha256"]:
            rep.problems.append(f"{path}: SHA-256 {got} differs from metadata.json {f['sha256']}")
        content = content_checksum(table)
        if content != f["content_sha256"]:
            rep.problems.append(f"{path}: content checksum differs from metadata.json")
        if ref is not None and content != ref["files"][name]["content_sha256"]:
            rep.problems.append(f"{path}: content checksum differs from the card {ref_path}")
        if table.num_rows != f["rows"]:
            rep.problems.append(f"{path}: {table.num_rows} rows, metadata.json says {f['rows']}")
        rep.checks.append(f"{name}: SHA-256, content checksum, {table.num_rows} rows")
    if ref is not None:
        rep.checks.append(f"content checksums equal those of {ref_path}")
    steps = ds.step_arrays()
    r = replay(ds)
    same = {
        "step": np.array_equal(r.step, steps["step"]),
        "reward": np.array_equal(r.reward, steps["reward"]),
        "terminated": np.array_equal(r.terminated, steps["terminated"]),
        "truncated": np.array_equal(r.truncated, steps["truncated"]),
        "picked": np.array_equal(r.picked, steps["picked"]),
        "inventory": np.array_equal(r.inventory, steps["inventory"]),
        "length": np.array_equal(r.lengths, ds.episodes.column("length").to_numpy()),
    }
    assert r.observations is not None
    for k in OBS_KEYS:
        same[f"observation.{k}"] = np.array_equal(r.observations[k], steps["observation"][k])
    final = ds.final_observations()
    fin = observe(r.final)
    for k in OBS_KEYS:
        same[f"final_observation.{k}"] = np.array_equal(fin[k], final[k])
    bad = [k for k, v in same.items() if not v]
    if bad:
        rep.problems.append(f"replay differs from the stored episodes in: {', '.join(bad)}")
    maps = [generate_map(ds.layout, int(s)) for s in ds.episodes.column("seed").to_numpy()]
    actions, subgoals = _expert_actions(ds, maps)
    if not np.array_equal(actions, steps["action"]):
        rep.problems.append(f"the {ds.metadata['expert']} expert does not play the stored actions")
    elif not np.array_equal(subgoals, steps["subgoal"]):
        rep.problems.append(f"the {ds.metadata['expert']} expert reports other subgoals")
    rep.checks.append(f"replayed {len(ds)} episodes ({ds.steps.num_rows} steps) exactly")
    return rep


# --------------------------------------------------------------------------------------------
# Download


class ResumingDownloader:
    """A pooch downloader that retries a dropped transfer, resuming it with an HTTP Range.

    A server that ignores the Range (answers 200) is read again from the start.
    """

    def __init__(
        self,
        retries: int = 3,
        timeout: float = 30.0,
        backoff: float = 1.0,
        on_bytes: Callable[[int, int | None], None] | None = None,
    ) -> None:
        self.retries, self.timeout, self.backoff, self.on_bytes = (
            retries,
            timeout,
            backoff,
            on_bytes,
        )
        self.requests_made: list[dict[str, str]] = []  # headers sent, for tests and logs

    def __call__(self, url: str, output_file: Any, pooch: Any, check_only: bool = False) -> Any:
        import time

        import requests

        if check_only:
            return requests.head(url, timeout=self.timeout, allow_redirects=True).ok
        done, total, last_error = 0, None, None
        with open(output_file, "w+b") if isinstance(output_file, str) else output_file as out:
            for attempt in range(self.retries + 1):
                headers = {"Range": f"bytes={done}-"} if done else {}
                self.requests_made.append(headers)
                try:
                    with requests.get(url, headers=headers, stream=True, timeout=self.timeout) as r:
                        r.raise_for_status()
                        if done and r.status_code != 206:
                            out.seek(0)
                            out.truncate()
                            done = 0
                        if total is None or r.status_code == 200:
                            length = r.headers.get("Content-Length")
                            total = done + int(length) if length is not None else None
                        for chunk in r.iter_content(chunk_size=1 << 12):
                            out.write(chunk)
                            done += len(chunk)
                            if self.on_bytes:
                                self.on_bytes(done, total)
                    if total is None or done >= total:
                        return None
                    last_error = OSError(f"connection closed after {done} of {total} bytes")
                except requests.HTTPError:
                    raise
                except requests.RequestException as e:
                    last_error = e
                if attempt < self.retries and self.backoff:
                    time.sleep(self.backoff * (attempt + 1))
        raise requests.ConnectionError(
            f"{url}: transfer failed after {self.retries + 1} attempts: {last_error}"
        )


def resolve_base_url(explicit: str | None = None) -> str:
    """The release URL: ``explicit``, ``$RECALLGRID_DATASETS_URL`` or :data:`DEFAULT_BASE_URL`."""
    return (explicit or os.environ.get(URL_ENV) or DEFAULT_BASE_URL).rstrip("/")


def reference_metadata(
    dataset_id: str, cards_dir: str | os.PathLike[str] | None = None
) -> dict[str, Any]:
    """The committed metadata.json of a dataset: what a download must match."""
    spec = parse_id(dataset_id)
    path = Path(cards_dir or CARDS_DIR) / spec.folder / "metadata.json"
    if not path.is_file():
        raise DatasetError(f"{path}: the dataset's reference metadata.json is missing")
    return json.loads(path.read_text(encoding="utf-8"))


def download(
    dataset_id: str,
    base_url: str | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    cards_dir: str | os.PathLike[str] | None = None,
    retries: int = 3,
    backoff: float = 1.0,
    progress: bool = False,
    downloader: ResumingDownloader | None = None,
) -> Path:
    """Fetch a dataset's files over HTTP into the cache, each checked against the SHA-256 of
    its reference metadata.json; returns the dataset's folder.

    Files are staged in a temporary folder beside the dataset and moved in only once all of
    them match, metadata.json last; a failed or corrupt download leaves nothing behind.
    """
    import pooch
    import requests

    spec = parse_id(dataset_id)
    meta = reference_metadata(spec.id, cards_dir)
    url = resolve_base_url(base_url)
    folder = dataset_dir(spec.id, cache_dir)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        with _ByteProgress(progress) as bar:
            for name in FILES:
                expected = meta["files"][name]["sha256"]
                task = bar.add(f"{spec.id} {name}", meta["files"][name]["bytes"])
                dl = downloader or ResumingDownloader(
                    retries=retries,
                    backoff=backoff,
                    on_bytes=functools.partial(_bar_bytes, bar, task),
                )
                asset = f"{url}/{spec.asset_name(name)}"
                try:
                    pooch.retrieve(
                        asset, known_hash=expected, fname=name, path=staging, downloader=dl
                    )
                except ValueError as e:
                    raise DatasetError(
                        f"{name} of {spec.id} from {asset}: SHA-256 does not match metadata.json "
                        f"({expected}); the file was refused and removed. ({e})"
                    ) from e
                except requests.RequestException as e:
                    raise DatasetError(f"{name} of {spec.id}: download failed: {e}") from e
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metadata.json").unlink(missing_ok=True)
        for name in FILES:
            os.replace(staging / name, folder / name)
        _write_text(json.dumps(meta, indent=2) + "\n", folder / "metadata.json")
        _write_text(render_card(meta), folder / "README.md")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder


def _bar_bytes(bar: _ByteProgress, task: int, done: int, total: int | None) -> None:
    bar.update(task, done)


class _ByteProgress:
    """A rich progress bar of bytes, or nothing."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._p: Any = None

    def __enter__(self) -> _ByteProgress:
        if self.enabled:
            from rich.progress import DownloadColumn, Progress, TransferSpeedColumn

            self._p = Progress(
                *Progress.get_default_columns(), DownloadColumn(), TransferSpeedColumn()
            )
            self._p.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._p is not None:
            self._p.__exit__(*exc)

    def add(self, desc: str, total: int) -> int:
        return self._p.add_task(desc, total=total) if self._p is not None else 0

    def update(self, task: int, completed: int) -> None:
        if self._p is not None:
            self._p.update(task, completed=completed)


# --------------------------------------------------------------------------------------------
# Export


def export_minari(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    force: bool = False,
) -> Any:
    """The dataset as a Minari dataset of the same id (in ``$MINARI_DATASETS_PATH``)."""
    import minari
    from minari.data_collector import EpisodeBuffer

    ds = load(dataset_id, cache_dir)
    if ds.id in minari.list_local_datasets():
        if not force:
            raise DatasetError(f"Minari already has a local dataset {ds.id!r}; pass --force")
        minari.delete_dataset(ds.id)
    buffers = []
    for ep in ds.iter_episodes():
        obs = {
            k: np.concatenate([v, ep.final_observation[k][None]])
            for k, v in ep.observations.items()
        }
        buffers.append(
            EpisodeBuffer(
                id=ep.episode_id,
                seed=ep.seed,
                observations=obs,
                actions=ep.actions,
                rewards=list(ep.rewards),
                terminations=list(ep.terminations),
                truncations=list(ep.truncations),
                # Minari's infos start with the reset's: L + 1 entries, like observations;
                # (L + 1, 1) because its arrow storage cannot decode scalar entries.
                infos={
                    "subgoal": np.concatenate([ep.subgoals, [SUBGOAL_NONE]])[:, None],
                    "picked": np.concatenate([[-1], ep.picked])[:, None],
                    "inventory": np.concatenate([[0.0], ep.inventory])[:, None],
                },
            )
        )
    return minari.create_dataset_from_buffers(
        dataset_id=ds.id,
        buffer=buffers,
        env=ds.metadata["env_spec"]["id"],
        eval_env=ds.metadata["env_spec"]["id"],
        algorithm_name=f"{ds.metadata['expert']} expert",
        code_permalink="https://github.com/recallgrid/recallgrid",
        author="RecallGrid",
        author_email="recallgrid@users.noreply.github.com",
        ref_min_score=ds.metadata["ref_min_score"],
        ref_max_score=ds.metadata["ref_max_score"],
        description=render_card(ds.metadata),
        data_format="arrow",
    )


MCAP_EPISODE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "recallgrid.Episode",
    "properties": {
        "episode_id": {"type": "integer"},
        "seed": {"type": "integer"},
        "length": {"type": "integer"},
        "return": {"type": "number"},
        "success": {"type": "boolean"},
        "optimal_length": {"type": "integer"},
        "final_observation": {"type": "object"},
    },
}
MCAP_STEP_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "recallgrid.Step",
    "properties": {
        "episode_id": {"type": "integer"},
        "step": {"type": "integer"},
        "observation": {"type": "object", "description": "observation_space keys -> nested lists"},
        "action": {"type": "integer"},
        "reward": {"type": "number"},
        "terminated": {"type": "boolean"},
        "truncated": {"type": "boolean"},
        "subgoal": {"type": "integer"},
        "picked": {"type": "integer"},
        "inventory": {"type": "number"},
    },
}
MCAP_STEP_NS = 100_000_000  # log time between steps: 10 steps a second on a viewer's timeline


def export_mcap(
    dataset_id: str,
    output: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """The dataset as one .mcap file: JSON messages on ``/episode`` (one an episode, at its
    start) and ``/step`` (one a step), on a synthetic clock; the metadata as an MCAP metadata
    record ``recallgrid.dataset``."""
    from mcap.writer import Writer

    ds = load(dataset_id, cache_dir)
    out = Path(output)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            w = Writer(f)
            w.start(profile="", library=f"recallgrid {_versions()['recallgrid']}")
            chans = {}
            for topic, schema in (("/episode", MCAP_EPISODE_SCHEMA), ("/step", MCAP_STEP_SCHEMA)):
                sid = w.register_schema(
                    name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
                )
                chans[topic] = w.register_channel(
                    topic=topic, message_encoding="json", schema_id=sid
                )
            w.add_metadata("recallgrid.dataset", {"metadata.json": json.dumps(ds.metadata)})
            t, seq = 0, 0
            ep_rows = ds.episodes.drop_columns(
                ["constant_observation", "final_observation"]
            ).to_pylist()
            for ep, row in zip(ds.iter_episodes(), ep_rows, strict=True):
                msg = dict(row)
                msg["final_observation"] = {k: v.tolist() for k, v in ep.final_observation.items()}
                w.add_message(chans["/episode"], t, json.dumps(msg).encode(), t, seq)
                seq += 1
                for k in range(len(ep)):
                    step = {
                        "episode_id": ep.episode_id,
                        "step": k,
                        "observation": {key: v[k].tolist() for key, v in ep.observations.items()},
                        "action": int(ep.actions[k]),
                        "reward": float(ep.rewards[k]),
                        "terminated": bool(ep.terminations[k]),
                        "truncated": bool(ep.truncations[k]),
                        "subgoal": int(ep.subgoals[k]),
                        "picked": int(ep.picked[k]),
                        "inventory": float(ep.inventory[k]),
                    }
                    w.add_message(chans["/step"], t, json.dumps(step).encode(), t, seq)
                    seq += 1
                    t += MCAP_STEP_NS
            w.finish()

    _atomic_write(out, write)
    return out


# --------------------------------------------------------------------------------------------
# CLI


def _status(dataset_id: str, cache_dir: str | None) -> tuple[str, str, str]:
    folder = dataset_dir(dataset_id, cache_dir)
    if not (folder / "metadata.json").is_file():
        return "absent", "–", "–"
    try:
        m = _read_metadata(folder)
    except DatasetError:
        return "broken", "–", "–"
    return "cached", f"{m['total_episodes']:,}", f"{m['total_steps']:,}"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="recallgrid datasets", description="Expert demonstration datasets of RecallGrid."
    )
    p.add_argument(
        "--cache", default=None, help=f"cache root (default: ${CACHE_ENV} or user cache)"
    )
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the datasets and whether they are in the cache")
    b = sub.add_parser("build", help="build datasets into the cache (deterministic)")
    b.add_argument("id", help="a dataset id or 'all'")
    b.add_argument("--episodes", type=int, default=DEFAULT_EPISODES)
    b.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes (default 1: one builds 1,000 episodes in a fraction of a second, and "
        "starting more costs seconds; worth it for builds of many thousand episodes)",
    )
    b.add_argument(
        "--write-cards",
        action="store_true",
        help="also write metadata.json and README.md into the cards folder (datasets/)",
    )
    b.add_argument("--cards", default=None, help="cards folder (default: the repo's datasets/)")
    d = sub.add_parser("download", help="download released datasets into the cache")
    d.add_argument("id", help="a dataset id or 'all'")
    d.add_argument("--base-url", default=None, help=f"default: ${URL_ENV} or {DEFAULT_BASE_URL}")
    d.add_argument("--retries", type=int, default=3)
    d.add_argument("--cards", default=None, help="cards folder holding the reference metadata")
    v = sub.add_parser("verify", help="recompute checksums and replay every episode")
    v.add_argument("id", help="a dataset id or 'all'")
    v.add_argument("--cards", default=None, help="cards folder holding the reference metadata")
    e = sub.add_parser("export", help="export a dataset to Minari or MCAP")
    e.add_argument("id", help="a dataset id")
    e.add_argument("--format", required=True, choices=("minari", "mcap"))
    e.add_argument("--output", default=None, help="MCAP file (default: <id as a name>.mcap)")
    e.add_argument("--force", action="store_true", help="replace an existing Minari dataset")
    return p


def cli_main(argv: list[str]) -> int:
    """``recallgrid datasets list | build | download | verify | export``; returns the exit code."""
    args = _parser().parse_args(argv)
    from rich.console import Console

    out, err = Console(), Console(stderr=True)
    try:
        if args.command == "list":
            from rich.table import Table

            t = Table("id", "env", "status", "episodes", "steps")
            for did in DATASET_IDS:
                t.add_row(did, env_id(parse_id(did).layout), *_status(did, args.cache))
            out.print(t)
            return 0
        if args.command == "build":
            for did in resolve_ids(args.id):
                path = build(did, args.episodes, args.cache, args.workers, progress=True)
                m = _read_metadata(path)
                out.print(f"built {did}: {m['total_steps']:,} steps in {path}")
                if args.write_cards:
                    out.print(f"  card: {write_cards(did, args.cache, args.cards)}")
            return 0
        if args.command == "download":
            for did in resolve_ids(args.id):
                path = download(
                    did, args.base_url, args.cache, args.cards, retries=args.retries, progress=True
                )
                out.print(f"downloaded {did} to {path}")
            return 0
        if args.command == "verify":
            failed = 0
            for did in resolve_ids(args.id):
                rep = verify(did, args.cache, args.cards)
                if rep.ok:
                    out.print(f"[green]ok[/green] {did}: " + "; ".join(rep.checks))
                else:
                    failed += 1
                    for p in rep.problems:
                        err.print(f"[red]FAIL[/red] {did}: {p}")
            return 1 if failed else 0
        if args.command == "export":
            did = parse_id(args.id).id
            if args.format == "minari":
                mds = export_minari(did, args.cache, force=args.force)
                out.print(f"exported {did} to Minari ({mds.total_episodes} episodes)")
            else:
                target = args.output or did.replace("/", "_") + ".mcap"
                out.print(f"exported {did} to {export_mcap(did, target, args.cache)}")
            return 0
    except DatasetError as e:
        err.print(f"error: {e}", markup=False, highlight=False)
        return 1
    return 2


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
