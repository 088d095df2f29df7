"""Expert demonstration datasets: build, store, load, verify, download and export.

One dataset per built-in layout and expert, ``recallgrid/<layout>/<expert>-v<N>`` (experts:
``greedy``, ``optimal``). Episode ``i`` of a dataset plays the map of seed ``i``; dataset seeds
are always drawn from the *training* range ``0 .. 999_999`` (:data:`TRAIN_SEEDS`), disjoint from
the evaluation sets, whose seeds start at :data:`EVAL_SEED_START`.

A dataset is a folder in the cache (``<cache>/datasets/<layout>/<expert>-v<N>/``; ``<cache>`` is
the platformdirs user cache dir of ``recallgrid``, or ``$RECALLGRID_CACHE``) holding
``metadata.json``, the card ``README.md`` and one folder of Parquet parts per table, part ``k``
holding episodes ``k * CHUNK_EPISODES ..`` (so ``pyarrow.dataset.dataset(folder / "steps")``,
``pandas.read_parquet`` and DuckDB's ``read_parquet('steps/*.parquet')`` read a whole table, in
episode order):

- ``steps/part-NNNNN.parquet``: one row per step, ordered by (episode_id, step). Row ``k`` of an
  episode is: saw ``observation``, did ``action``, got ``reward``; ``inventory`` is after the
  step. The observation is a struct column with one field per :func:`observation_space` key
  that a step can change (:data:`STEP_KEYS`), each a (nested) fixed-size list with the space's
  dtype.
- ``episodes/part-NNNNN.parquet``: one row per episode, with its ``constant_observation`` (the
  keys fixed by the map, :data:`EPISODE_KEYS`: walls, item positions and types, histories,
  start, goal; stored once instead of at every step) and its ``final_observation`` (after the
  last step).

:meth:`Dataset.step_arrays`, :meth:`Dataset.iter_episodes` and the exports put the two tables
together: every key of the observation at every step.

``metadata.json`` (the committed copy lives in ``datasets/<layout>/<expert>-v<N>/``, next to its
generated ``README.md`` card) holds the spaces, the env spec, the seeds, the expert's scores,
reference min/max scores, versions, each table's rows, parts and column types, and per part
file its rows, episodes, SHA-256 and a *content* checksum: SHA-256 over a canonical
serialisation of the column values, so it does not change with the Parquet writer's version.
Heavy optional imports (pooch, requests, minari, mcap) stay inside the functions that need them.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from gymnasium import spaces

from benchmark.constants import NUM_ACTIONS, SUBGOAL_NONE
from benchmark.core.observation import OBS_KEYS, observation_space, observe
from benchmark.core.rules import State, init_state, step
from benchmark.datasets.cards import render_card
from benchmark.datasets.spec import (
    CHUNK_EPISODES,
    DEFAULT_EPISODES,
    EVAL_SEED_START,
    PLAN_THREADS,
    RANDOM_POLICY_SEED,
    REFERENCE_EPISODES,
    STORAGE,
    TABLES,
    TRAIN_SEEDS,
    DatasetError,
    DatasetSpec,
    dataset_dir,
    layout_of,
    parse_id,
    part_name,
    versions,
)
from benchmark.datasets.store import (
    check_written,
    observations_to_arrow,
    replace_folder,
    serialise_space,
    staging_folder,
    type_name,
    write_part,
    write_text,
)
from benchmark.envs.registration import env_id
from benchmark.executor import Executor, get_executor
from benchmark.experts import greedy_choice, optimal_plans
from benchmark.experts.rollout import BatchPolicy
from benchmark.maps.generator import Map, generate_maps
from benchmark.maps.layouts import Layout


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


# The observation keys a step row holds (the ones a step can change) and the ones the episode
# row holds (fixed by the map, stored once per episode and repeated over its steps on loading),
# each in the observation space's order (gymnasium sorts the keys of a Dict space).
STEP_KEYS = ("inventory", "items_present", "known_types", "known_values", "position", "steps")
EPISODE_KEYS = ("goal", "history", "item_positions", "item_types", "start", "walls")
if sorted(STEP_KEYS + EPISODE_KEYS) != sorted(OBS_KEYS):
    raise ImportError("STEP_KEYS and EPISODE_KEYS must split benchmark.core.observation.OBS_KEYS")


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


def _build_part(job: tuple[str, str, int, int, int, int, str]) -> dict[str, Any]:
    """One unit of work, run by a worker: play the episodes of one part, write its steps and
    episodes parts into the staging folder, and return only what the driver needs (the files'
    entries, the columns' types, sums of the scores, the reference score if played here)."""
    layout_name, expert, index, first, count, reference, staging = job
    seeds = np.arange(first, first + count)
    steps, eps, optimal_returns, ref_min = _episode_tables(
        layout_of(layout_name), expert, seeds, reference
    )
    steps = _rebase(steps, first)
    eps = _rebase(eps, first)
    folder = Path(staging)
    return {
        "files": {
            part_name(t, index): write_part(table, folder, part_name(t, index), first, count)
            for t, table in (("steps", steps), ("episodes", eps))
        },
        "columns": {t: _columns(table) for t, table in (("steps", steps), ("episodes", eps))},
        "sums": {
            "success": int(np.sum(eps.column("success").to_numpy())),
            "return": float(np.sum(eps.column("return").to_numpy())),
            "length": int(np.sum(eps.column("length").to_numpy())),
            "recalls": int(np.sum(eps.column("recalls").to_numpy())),
            "optimal_return": float(np.sum(optimal_returns)),
        },
        "ref_min": ref_min,
        "worker_max_rss": _max_rss(),
    }


def _max_rss() -> int:
    """This process's peak resident memory in bytes (0 where it cannot be read)."""
    try:
        import resource
    except ImportError:  # not on Windows
        return 0
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # KiB on Linux


def _columns(table: pa.Table) -> dict[str, str]:
    return {c: type_name(table.schema.field(c).type) for c in table.column_names}


def _rebase(table: pa.Table, offset: int) -> pa.Table:
    if offset == 0:
        return table
    i = table.column_names.index("episode_id")
    ids = pa.array(table.column(i).to_numpy() + offset)
    return table.set_column(i, "episode_id", ids)


def reference_min_score(layout: Layout, episodes: int, maps: Sequence[Map] | None = None) -> float:
    """Mean return of the uniform random policy on the first ``min(episodes, 100)`` seeds (whose
    maps may be given)."""
    n = max(1, min(episodes, REFERENCE_EPISODES))
    if maps is None or [m.seed for m in maps] != list(range(n)):
        maps = generate_maps(layout, range(n))
    return float(_returns(init_state(layout, maps), random_policy()).mean())


def _chunks(episodes: int) -> list[tuple[int, int]]:
    """(first episode, count) of each part: CHUNK_EPISODES episodes, the last one fewer. It
    depends on the episode count only, so the parts are the same for any workers."""
    return [
        (first, min(CHUNK_EPISODES, episodes - first))
        for first in range(0, episodes, CHUNK_EPISODES)
    ]


def build(
    dataset_id: str,
    episodes: int = DEFAULT_EPISODES,
    cache_dir: str | os.PathLike[str] | None = None,
    workers: int | None = 1,
    progress: bool = False,
    executor: str | None = None,
    stats: dict[str, Any] | None = None,
) -> Path:
    """Build a dataset into the cache (deterministically); returns its folder.

    Each part of CHUNK_EPISODES episodes is played and written by a worker (``executor``:
    ``local`` or ``ray``, see :func:`benchmark.executor.get_executor`; None:
    ``$RECALLGRID_EXECUTOR`` or local) into a staging folder beside the dataset's, which then
    replaces the dataset's folder whole. The driver never holds the tables, only each part's
    checksums and sums. The files are the same bytes for any workers and executor. ``stats``,
    if given, gets ``parts`` and ``worker_max_rss`` (the largest peak memory a worker reported,
    in bytes).
    """
    spec = parse_id(dataset_id)
    if not 1 <= episodes <= len(TRAIN_SEEDS):
        raise DatasetError(f"episodes must be in 1..{len(TRAIN_SEEDS)}, got {episodes}")
    layout = layout_of(spec.layout_key)
    chunks = _chunks(episodes)
    reference = max(1, min(episodes, REFERENCE_EPISODES))  # maps of the random policy's score
    out = dataset_dir(spec.id, cache_dir)
    staging = staging_folder(out)
    jobs = [
        (
            spec.layout_key,
            spec.expert,
            index,
            first,
            count,
            reference if first == 0 and count >= reference else 0,
            str(staging),
        )
        for index, (first, count) in enumerate(chunks)
    ]
    desc = f"building {spec.id}" if progress else None
    results: list[dict[str, Any]] = []
    try:
        for table in TABLES:
            (staging / table).mkdir(mode=0o777)
        pool = _executor(workers if len(jobs) > 1 else 1, executor)
        try:
            results = list(pool.map(_build_part, jobs, desc=desc))
        finally:
            pool.close()
        by_table: dict[str, dict[str, Any]] = {t: {} for t in TABLES}
        for r in results:
            for name, entry in r["files"].items():
                by_table[name.split("/")[0]][name] = entry
        files = {name: e for t in TABLES for name, e in by_table[t].items()}
        check_written(staging, files)
        ref_min = next((r["ref_min"] for r in results if r["ref_min"] is not None), None)
        if ref_min is None:  # the first part was too small to hold the reference maps
            ref_min = reference_min_score(layout, episodes)
        meta = _metadata(spec, layout, results, ref_min, files)
        write_text(json.dumps(meta, indent=2) + "\n", staging / "metadata.json")
        write_text(render_card(meta), staging / "README.md")
        replace_folder(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    if stats is not None:
        stats["parts"] = len(chunks)
        stats["worker_max_rss"] = max(r["worker_max_rss"] for r in results)
    return out


def _executor(workers: int | None, backend: str | None) -> Executor:
    """``get_executor``, with a missing Ray or an unknown backend as a ``DatasetError``."""
    import importlib.util

    try:
        pool = get_executor(workers, backend)
    except ValueError as e:
        raise DatasetError(str(e)) from e
    if type(pool).__name__ == "RayExecutor" and importlib.util.find_spec("ray") is None:
        raise DatasetError("the ray executor needs Ray: pip install 'recallgrid[ray]'")
    return pool


def _fsum(results: list[dict[str, Any]], key: str) -> float:
    return math.fsum(r["sums"][key] for r in results)


def _metadata(
    spec: DatasetSpec,
    layout: Layout,
    results: list[dict[str, Any]],
    ref_min_score: float,
    files: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    n = sum(e["episodes"] for name, e in files.items() if name.startswith("episodes/"))
    tables = {
        t: {
            "path": f"{t}/",
            "parts": sum(1 for name in files if name.startswith(f"{t}/")),
            "rows": sum(e["rows"] for name, e in files.items() if name.startswith(f"{t}/")),
            "bytes": sum(e["bytes"] for name, e in files.items() if name.startswith(f"{t}/")),
            "columns": results[0]["columns"][t],
        }
        for t in TABLES
    }
    return {
        "dataset_id": spec.id,
        "dataset_version": spec.version,
        "layout": spec.layout_key,
        "layout_version": layout.version,
        "expert": spec.expert,
        "privileged_expert": spec.expert == "optimal",
        "env_spec": {"id": env_id(spec.layout_key), "kwargs": {"layout": spec.layout_key}},
        "seeds": {
            "first": 0,
            "count": n,
            "rule": "episode i plays the map of seed i",
            "training_range": [TRAIN_SEEDS.start, TRAIN_SEEDS.stop - 1],
            "evaluation_seeds_from": EVAL_SEED_START,
        },
        "total_episodes": n,
        "total_steps": tables["steps"]["rows"],
        "scores": {
            "success_rate": _fsum(results, "success") / n,
            "mean_return": _fsum(results, "return") / n,
            "mean_length": _fsum(results, "length") / n,
            "mean_recalls": _fsum(results, "recalls") / n,
        },
        "ref_min_score": ref_min_score,
        "ref_max_score": _fsum(results, "optimal_return") / n,
        "reference": {
            "min": f"uniform random policy, seed {RANDOM_POLICY_SEED}, "
            f"first {min(n, REFERENCE_EPISODES)} seeds",
            "max": "optimal expert, every dataset seed",
        },
        "observation_space": serialise_space(observation_space(layout)),
        "observation_storage": {
            "steps:observation": list(STEP_KEYS),
            "episodes:constant_observation": list(EPISODE_KEYS),
            "episodes:final_observation": list(STEP_KEYS),
        },
        "action_space": serialise_space(spaces.Discrete(NUM_ACTIONS)),
        "storage": STORAGE,
        "chunk_episodes": CHUNK_EPISODES,
        "tables": tables,
        "files": files,
        "versions": versions(),
    }
