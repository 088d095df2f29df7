"""Verifying a dataset: file and content checksums against the committed metadata, and every
episode replayed on the core."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from benchmark.core.observation import OBS_KEYS, observe
from benchmark.core.rules import State
from benchmark.datasets.builder import PlanPolicy, greedy_policy, plan_subgoals
from benchmark.datasets.loader import Dataset, load
from benchmark.datasets.progress import Progress
from benchmark.datasets.spec import CARDS_DIR, TABLES, DatasetError, parse_id
from benchmark.datasets.store import content_checksum, file_sha256, read_parquet
from benchmark.experts import optimal_plan
from benchmark.experts.rollout import Rollout, run_batch
from benchmark.maps.generator import Map, generate_map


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
    progress: bool = False,
) -> VerifyReport:
    """Recompute every checksum and replay every episode; report what differs (``progress``:
    a bar over the checks)."""
    with Progress(f"verifying {parse_id(dataset_id).id}", 4, progress) as bar:
        return _verify(dataset_id, cache_dir, cards_dir, bar)


def _verify(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None,
    cards_dir: str | os.PathLike[str] | None,
    bar: Progress,
) -> VerifyReport:
    spec = parse_id(dataset_id)
    rep = VerifyReport(spec.id)
    try:
        ds = load(spec.id, cache_dir)
    except DatasetError as e:
        rep.problems.append(str(e))
        return rep
    ref_path = Path(cards_dir or CARDS_DIR) / spec.folder / "metadata.json"
    ref = json.loads(ref_path.read_text()) if ref_path.is_file() else None
    if ref is not None and (
        ref["total_episodes"] != ds.metadata["total_episodes"] or "storage" not in ref
    ):
        ref = None  # a build of another size (or an old card): nothing to compare it with
    ref_files = ref["files"] if ref is not None else None
    for table in TABLES:
        names = [n for n in ds.metadata["files"] if n.startswith(f"{table}/")]
        rows = 0
        for name in names:
            f = ds.metadata["files"][name]
            path = ds.path / name
            part = read_parquet(path)
            rows += part.num_rows
            got = file_sha256(path)
            if got != f["sha256"]:
                rep.problems.append(
                    f"{path}: SHA-256 {got} differs from metadata.json {f['sha256']}"
                )
            content = content_checksum(part)
            if content != f["content_sha256"]:
                rep.problems.append(f"{path}: content checksum differs from metadata.json")
            if ref_files is not None and content != ref_files.get(name, {}).get("content_sha256"):
                rep.problems.append(f"{path}: content checksum differs from the card {ref_path}")
            if part.num_rows != f["rows"]:
                rep.problems.append(f"{path}: {part.num_rows} rows, metadata.json says {f['rows']}")
        extra = sorted(
            p.relative_to(ds.path).as_posix()
            for p in (ds.path / table).iterdir()
            if p.relative_to(ds.path).as_posix() not in ds.metadata["files"]
        )
        if extra:
            rep.problems.append(
                f"{ds.path / table}: files not in metadata.json (readers of the folder would "
                f"read them too): {', '.join(extra)}"
            )
        rep.checks.append(
            f"{table}: {len(names)} part{'s' if len(names) != 1 else ''}, SHA-256 and content "
            f"checksum each, {rows} rows"
        )
        bar.advance()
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
    bar.advance()
    bad = [k for k, v in same.items() if not v]
    if bad:
        rep.problems.append(f"replay differs from the stored episodes in: {', '.join(bad)}")
    maps = [generate_map(ds.layout, int(s)) for s in ds.episodes.column("seed").to_numpy()]
    actions, subgoals = _expert_actions(ds, maps)
    if not np.array_equal(actions, steps["action"]):
        rep.problems.append(f"the {ds.metadata['expert']} expert does not play the stored actions")
    elif not np.array_equal(subgoals, steps["subgoal"]):
        rep.problems.append(f"the {ds.metadata['expert']} expert reports other subgoals")
    bar.advance()
    rep.checks.append(f"replayed {len(ds)} episodes ({ds.steps.num_rows} steps) exactly")
    return rep
