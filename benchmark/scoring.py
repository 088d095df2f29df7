"""The scorer: any submitted policy on the fixed evaluation sets, with the paper's metrics.

Episodes run in chunks through the executor (local processes by default). In each chunk the
environment lives in the scorer's process and the policy in its own (:mod:`benchmark.sandbox`),
except the privileged optimal expert, which is handed the map. Results go to ``OUT/summary.json``
and ``OUT/episodes.parquet``; recordings to ``OUT/recordings/``.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.env import RecallGridEnv, check_action
from benchmark.episode import EpisodeLog
from benchmark.evalsets import EVAL_MAPS, EvalSet, data_dir, load_evalset
from benchmark.executor import get_executor
from benchmark.layouts import LAYOUT_NAMES
from benchmark.metrics import summarize
from benchmark.sandbox import Limits, PolicyFailure, PolicyProcess
from benchmark.submission import display_name, is_privileged, load_policy


def versions() -> dict[str, str]:
    """The package versions a result depends on."""
    import gymnasium

    import benchmark

    return {
        "recallgrid": benchmark.__version__,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
    }


@dataclass(frozen=True)
class _Chunk:
    policy: str
    layout: str
    indices: tuple[int, ...]
    limits: Limits
    keep_observations: bool


@dataclass
class LayoutResult:
    """One layout's summary and episode logs."""

    layout: str
    summary: dict[str, Any]
    episodes: list[EpisodeLog] = field(repr=False)


class _InProcess:
    """A privileged built-in run in the scorer's process (it is handed the map)."""

    def __init__(self, spec: str, evalset: EvalSet) -> None:
        self.policy = load_policy(spec, evalset.layout)
        self.subgoals = callable(getattr(self.policy, "subgoal", None))
        self.alive = True

    def reset(self, observation: dict, info: dict, timeout: float) -> None:
        self.policy.reset(observation, info)

    def act(self, observation: dict, timeout: float) -> tuple[Any, int | None]:
        a = self.policy.act(observation)
        return a, (self.policy.subgoal() if self.subgoals else None)

    def close(self) -> None:
        pass


def _play(env: RecallGridEnv, runner: Any, evalset: EvalSet, i: int, chunk: _Chunk) -> EpisodeLog:
    m = evalset.maps[i]
    obs, info = env.reset(options={"map": m})
    meta = {
        "layout": chunk.layout,
        "map_index": i,
        "map_seed": m.seed,
        "evalset": evalset.name,
        "evalset_sha256": evalset.sha256,
        "policy": chunk.policy,
        "versions": versions(),
    }
    log = EpisodeLog(
        meta=meta,
        start_cell=m.start_cell,
        item_cells=m.item_cells.tolist(),
        item_types=m.item_types.tolist(),
        hidden_values=m.values.tolist(),
        optimal_length=evalset.optimal_lengths[i],
    )
    policy_info = {
        "layout": chunk.layout,
        "episode": i,
        "horizon": env.layout.horizon,
        "goal_score": env.layout.goal_score,
    }
    if isinstance(runner, _InProcess):
        policy_info["map"] = m
    deadline = time.monotonic() + chunk.limits.episode_timeout
    try:
        runner.reset(obs, policy_info, min(chunk.limits.step_timeout, chunk.limits.episode_timeout))
        while True:
            budget = min(chunk.limits.step_timeout, deadline - time.monotonic())
            raw, goal = runner.act(obs, budget)
            try:
                action = check_action(raw)
            except ValueError as e:
                log.status, log.message = "invalid", f"step {len(log.actions)}: {e}"
                break
            if chunk.keep_observations:
                log.observations.append(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            log.add_step(action, reward, goal, info, int(env.state.pos[0]))
            if terminated or truncated:
                log.success = bool(terminated)
                break
    except PolicyFailure as e:
        log.status, log.message = e.status, str(e)
    except Exception as e:  # a privileged in-process policy raising
        log.status, log.message = "error", repr(e)
    if chunk.keep_observations:
        log.observations.append(obs)
    return log


def _score_chunk(chunk: _Chunk) -> list[EpisodeLog]:
    evalset = load_evalset(chunk.layout)
    env = RecallGridEnv(evalset.layout)

    def start() -> Any:
        if is_privileged(chunk.policy):
            return _InProcess(chunk.policy, evalset)
        return PolicyProcess(chunk.policy, chunk.layout, chunk.limits, data_dir())

    runner = start()
    logs = []
    try:
        for i in chunk.indices:
            if not runner.alive:
                runner = start()
            logs.append(_play(env, runner, evalset, i, chunk))
    finally:
        runner.close()
    return logs


def check_submission(policy: str, layout: str = "maze", limits: Limits | None = None) -> None:
    """Load the submission once in its own process; raise ``PolicyFailure`` if it cannot load."""
    if is_privileged(policy):
        from benchmark.layouts import load_layout

        load_policy(policy, load_layout(layout))
        return
    PolicyProcess(policy, layout, limits or Limits(), data_dir()).close()


def score(
    policy: str,
    layout: str = "all",
    out: Path | str | None = None,
    episodes: int | None = None,
    workers: int | None = None,
    limits: Limits | None = None,
    record: bool = True,
    quiet: bool = False,
) -> dict[str, Any]:
    """Score ``policy`` on the evaluation set of ``layout`` (or ``all``); returns the summary.

    With ``out`` the summary, a per-episode Parquet table and (if ``record``) the recordings are
    written there. Raises ``PolicyFailure`` if the submission cannot be loaded at all.
    """
    layouts = list(LAYOUT_NAMES) if layout == "all" else [layout]
    for lay in layouts:
        if lay not in LAYOUT_NAMES:
            raise ValueError(
                f"unknown layout {lay!r}: expected one of {', '.join(LAYOUT_NAMES)} or all"
            )
    n = EVAL_MAPS if episodes is None else episodes
    if not 1 <= n <= EVAL_MAPS:
        raise ValueError(f"episodes must be within 1-{EVAL_MAPS}, got {n}")
    limits = limits or Limits()
    executor = get_executor(workers)
    n_workers = getattr(executor, "workers", 1)
    check_submission(policy, layouts[0], limits)
    out_dir = Path(out) if out is not None else None
    results = []
    for lay in layouts:
        evalset = load_evalset(lay)
        parts = np.array_split(np.arange(n), min(n_workers, n))
        chunks = [_Chunk(policy, lay, tuple(int(i) for i in p), limits, record) for p in parts]
        logs: list[EpisodeLog] = []
        recorder = _recorder(out_dir, policy, lay, evalset) if (record and out_dir) else None
        try:
            for part in executor.map(
                _score_chunk, chunks, desc=None if quiet else f"{display_name(policy)} {lay}"
            ):
                logs.extend(part)
                if recorder is not None:
                    for log in part:
                        recorder.add_episode(log)
        finally:
            if recorder is not None:
                recorder.close()
        summary = summarize([e.record() for e in logs])
        summary.update({"evalset": evalset.name, "evalset_sha256": evalset.sha256})
        results.append(LayoutResult(lay, summary, logs))
    doc = {
        "policy": policy,
        "name": display_name(policy),
        "privileged": is_privileged(policy),
        "versions": versions(),
        "layouts": {r.layout: r.summary for r in results},
    }
    if out_dir is not None:
        write_results(out_dir, doc, results)
    return doc


def _recorder(out_dir: Path, policy: str, layout: str, evalset: EvalSet) -> Any:
    from benchmark.recording import RunRecorder

    run_meta = {
        "policy": policy,
        "layout": layout,
        "evalset": evalset.name,
        "evalset_sha256": evalset.sha256,
        "versions": versions(),
    }
    return RunRecorder(
        out_dir / "recordings",
        f"{display_name(policy)}-{layout}",
        run_meta,
        layout=evalset.layout,
    )


def write_results(out_dir: Path, doc: dict[str, Any], results: list[LayoutResult]) -> None:
    """``summary.json`` and ``episodes.parquet``, each written to a temp file then renamed."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / "summary.json.tmp"
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    tmp.replace(out_dir / "summary.json")
    rows = [dict(e.record(), policy=doc["policy"]) for r in results for e in r.episodes]
    table = pa.Table.from_pylist(rows)
    tmp = out_dir / "episodes.parquet.tmp"
    pq.write_table(table, tmp)
    tmp.replace(out_dir / "episodes.parquet")


def format_table(doc: dict[str, Any]) -> Any:
    """A rich table of a summary: the paper's four metrics per layout."""
    from rich.table import Table

    t = Table(title=f"{doc['name']}{' (privileged reference)' if doc['privileged'] else ''}")
    for col in (
        "Layout",
        "Success Rate",
        "Low Success Rate",
        "Rewards/Episode",
        "Speed wrt. Optimal",
        "Failures",
    ):
        t.add_column(col, justify="left" if col == "Layout" else "right")
    for lay, s in doc["layouts"].items():
        lo, hi = s["success_rate_ci"]
        low = "n/a" if s["low_success_rate"] is None else f"{s['low_success_rate']:.3f}"
        fails = sum(v for k, v in s["statuses"].items() if k != "ok")
        t.add_row(
            lay,
            f"{s['success_rate']:.3f} [{lo:.2f}, {hi:.2f}]",
            low,
            f"{s['rewards_per_episode']:.2f}",
            f"{s['speed_wrt_optimal']:.3f}",
            str(fails),
        )
    return t
