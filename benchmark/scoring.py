"""The scorer: any submitted policy on the fixed evaluation sets, with the paper's metrics.

Episodes run one by one through the executor (local processes by default): each worker process
keeps its evaluation set, environment and policy process from one episode to the next. The
environment lives in the scorer's process and the policy in its own (:mod:`benchmark.sandbox`),
except the privileged optimal expert, which is handed the map. Results go to
``OUT/summary.json`` and ``OUT/episodes.parquet``; recordings to ``OUT/recordings/``, written
episode by episode in map order as they finish.

Resuming. A killed run leaves ``recordings/<run>.mcap.part`` (and ``.rrd.part``) holding every
episode that finished. ``score(..., resume=True)`` (``recallgrid score --resume``) reads the
episodes back from it, checks that it is the same run (policy, layout, evaluation set and its
checksum, episode count, limits, recallgrid version), plays only the missing maps and writes the
recordings anew in map order, so that every output equals what an uninterrupted run writes. The
files it read stay, renamed ``<run>.mcap.part.<k>``, until the new recordings are published; a
resumed run that is killed again resumes from all of them. Without ``resume`` an unfinished run
in the way is refused (:class:`ResumeError`), never mixed in.
"""

from __future__ import annotations

import glob
import json
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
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


# What a worker process keeps from one episode to the next: the evaluation set and env of the
# layout it last played, and the policy runner of the (policy, layout, limits) it last served.
_WORKER: dict[str, Any] = {}


def _worker_layout(layout: str) -> tuple[EvalSet, RecallGridEnv]:
    if _WORKER.get("layout") != layout:
        evalset = load_evalset(layout)
        _WORKER.update(layout=layout, evalset=evalset, env=RecallGridEnv(evalset.layout))
    return _WORKER["evalset"], _WORKER["env"]


def _worker_runner(chunk: _Chunk, evalset: EvalSet) -> Any:
    key = (chunk.policy, chunk.layout, chunk.limits)
    runner = _WORKER.get("runner")
    old = _WORKER.get("runner_key")
    if (
        isinstance(runner, PolicyProcess)
        and runner.alive
        and old is not None
        and old != key
        and old[::2] == key[::2]  # the same submission and limits, another layout
    ):
        runner.switch(chunk.layout)
        _WORKER["runner_key"] = key
    if runner is not None and (_WORKER["runner_key"] != key or not runner.alive):
        close_runners()
        runner = None
    if runner is None:
        if not _WORKER.get("finalizer"):  # close the policy process when this process exits
            import multiprocessing.util

            multiprocessing.util.Finalize(None, close_runners, exitpriority=10)
            _WORKER["finalizer"] = True
        if is_privileged(chunk.policy):
            runner = _InProcess(chunk.policy, evalset)
        else:
            runner = PolicyProcess(chunk.policy, chunk.layout, chunk.limits, data_dir())
        _WORKER.update(runner=runner, runner_key=key)
    return runner


def close_runners() -> None:
    """Close the policy process this process keeps for the next episode, if any."""
    runner = _WORKER.pop("runner", None)
    _WORKER.pop("runner_key", None)
    if runner is not None:
        runner.close()


def _score_chunk(chunk: _Chunk) -> list[EpisodeLog]:
    evalset, env = _worker_layout(chunk.layout)
    return [_play(env, _worker_runner(chunk, evalset), evalset, i, chunk) for i in chunk.indices]


def check_submission(policy: str, layout: str = "maze", limits: Limits | None = None) -> None:
    """Load the submission once in its own process; raise ``PolicyFailure`` if it cannot load."""
    if is_privileged(policy):
        from benchmark.layouts import load_layout

        load_policy(policy, load_layout(layout))
        return
    PolicyProcess(policy, layout, limits or Limits(), data_dir()).close()


class ResumeError(ValueError):
    """Partial recordings that cannot be resumed, or that are in the way of a fresh run."""


RESUME_FIELDS = ("policy", "layout", "evalset", "evalset_sha256", "episodes", "limits")


def run_meta(
    policy: str, layout: str, evalset: EvalSet, episodes: int, limits: Limits
) -> dict[str, Any]:
    """What a run's recordings say about it (their ``run_meta``); resuming compares it."""
    return {
        "policy": policy,
        "layout": layout,
        "evalset": evalset.name,
        "evalset_sha256": evalset.sha256,
        "episodes": episodes,
        "limits": asdict(limits),
        "versions": versions(),
    }


def run_name(policy: str, layout: str) -> str:
    """The file name stem of a run's recordings."""
    return f"{display_name(policy)}-{layout}"


def partial_files(rec_dir: Path, name: str) -> list[Path]:
    """A run's unfinished MCAP files: ``<name>.mcap.part`` and those kept by resumes (``.<k>``)."""
    stem = f"{name}.mcap.part"
    found = []
    for p in rec_dir.glob(glob.escape(stem) + "*"):
        rest = p.name[len(stem) :]
        if rest == "" or (rest[:1] == "." and rest[1:].isdigit()):
            found.append(p)
    return sorted(found, key=lambda p: (len(p.name), p.name))


@dataclass
class _Plan:
    """What one layout's run has on disk, and what is left to do."""

    name: str
    meta: dict[str, Any]
    recovered: dict[int, EpisodeLog] = field(default_factory=dict)  # map index -> episode
    sources: list[Path] = field(default_factory=list)  # the files they were read from
    done: bool = False  # published .mcap and .rrd with every episode: nothing to write


def _check_source(path: Path, theirs: dict[str, Any], ours: dict[str, Any]) -> None:
    def refuse(what: str, a: Any, b: Any) -> ResumeError:
        return ResumeError(
            f"{path}: {what} is {a!r}, this run's is {b!r}: it is another run and cannot be "
            "resumed (score into another --out, or delete the file to start over)"
        )

    for f in RESUME_FIELDS:
        if theirs.get(f) != ours[f]:
            raise refuse(f"run_meta field {f!r}", theirs.get(f, "<missing>"), ours[f])
    mine = ours["versions"]["recallgrid"]
    if (theirs.get("versions") or {}).get("recallgrid") != mine:
        got = (theirs.get("versions") or {}).get("recallgrid", "<missing>")
        raise refuse("run_meta field 'versions.recallgrid'", got, mine)


def _recover(rec_dir: Path, name: str, meta: dict[str, Any], resume: bool) -> _Plan:
    """Read (``resume``) or refuse (not ``resume``) what an earlier run left of this one."""
    from benchmark.recording import read_mcap

    plan = _Plan(name, meta)
    parts = partial_files(rec_dir, name)
    if not resume:
        if parts:
            raise ResumeError(
                f"{parts[0]}: an unfinished run of this policy and layout is there; pass "
                "--resume (resume=True) to continue it, or delete it to start over"
            )
        return plan
    final = rec_dir / f"{name}.mcap"
    n = meta["episodes"]
    if not parts and final.exists() and (rec_dir / f"{name}.rrd").exists():
        # A published run: kept as it is if it has every episode (no observations needed).
        theirs, episodes, truncated = read_mcap(final, observations=False)
        _check_source(final, theirs, meta)
        _add_recovered(plan, final, episodes)
        if not truncated and len(plan.recovered) == n:
            plan.done = True
            return plan
        plan = _Plan(name, meta)
    for src in ([final] if final.exists() else []) + parts:  # written anew from these
        theirs, episodes, _ = read_mcap(src)
        _check_source(src, theirs, meta)
        _add_recovered(plan, src, episodes)
    return plan


def _add_recovered(plan: _Plan, src: Path, episodes: list[EpisodeLog]) -> None:
    meta, n = plan.meta, plan.meta["episodes"]
    for ep in episodes:
        for f in ("policy", "layout", "evalset_sha256"):
            if ep.meta.get(f) != meta[f]:
                raise ResumeError(
                    f"{src}: episode of map {ep.meta.get('map_index')}: meta field {f!r} is "
                    f"{ep.meta.get(f)!r}, this run's is {meta[f]!r}"
                )
        i = ep.meta.get("map_index")
        if not isinstance(i, int) or not 0 <= i < n:
            raise ResumeError(f"{src}: an episode has map_index {i!r}, outside 0-{n - 1}")
        plan.recovered.setdefault(i, ep)
    plan.sources.append(src)


def score(
    policy: str,
    layout: str = "all",
    out: Path | str | None = None,
    episodes: int | None = None,
    workers: int | None = None,
    limits: Limits | None = None,
    record: bool = True,
    quiet: bool = False,
    resume: bool = False,
) -> dict[str, Any]:
    """Score ``policy`` on the evaluation set of ``layout`` (or ``all``); returns the summary.

    With ``out`` the summary, a per-episode Parquet table and (if ``record``) the recordings are
    written there. ``resume`` continues a killed run from its recordings in ``out`` (see the
    module docstring); it raises :class:`ResumeError` if they are of another run, and so does a
    fresh run that finds an unfinished one there. Raises ``PolicyFailure`` if the submission
    cannot be loaded at all.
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
    if resume and (out is None or not record):
        raise ValueError("resume continues from the recordings: it needs out and record=True")
    limits = limits or Limits()
    out_dir = Path(out) if out is not None else None
    rec_dir = out_dir / "recordings" if (record and out_dir is not None) else None
    evalsets = {lay: load_evalset(lay) for lay in layouts}
    plans = {}
    for lay in layouts:  # every layout is checked before any is played
        meta = run_meta(policy, lay, evalsets[lay], n, limits)
        name = run_name(policy, lay)
        plans[lay] = _recover(rec_dir, name, meta, resume) if rec_dir else _Plan(name, meta)
    executor = get_executor(workers)
    if any(len(p.recovered) < n for p in plans.values()):
        check_submission(policy, layouts[0], limits)
    results = []
    try:
        for lay in layouts:
            logs = _run_layout(executor, plans[lay], evalsets[lay], rec_dir, limits, quiet)
            summary = summarize([e.record() for e in logs])
            summary.update({"evalset": evalsets[lay].name, "evalset_sha256": evalsets[lay].sha256})
            results.append(LayoutResult(lay, summary, logs))
    finally:
        executor.close()
        close_runners()  # the serial executor's, kept in this process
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


def _run_layout(
    executor: Any,
    plan: _Plan,
    evalset: EvalSet,
    rec_dir: Path | None,
    limits: Limits,
    quiet: bool,
) -> list[EpisodeLog]:
    """Every episode of one layout in map order: recovered ones, then played ones, recorded."""
    meta, n = plan.meta, plan.meta["episodes"]
    if plan.done:
        return [plan.recovered[i] for i in range(n)]
    missing = [i for i in range(n) if i not in plan.recovered]
    if plan.recovered and not quiet:
        print(
            f"resuming {plan.name}: {len(plan.recovered)} of {n} episodes recovered from "
            f"{', '.join(str(p) for p in plan.sources)}; playing {len(missing)}",
            file=sys.stderr,
        )
    recorder = None
    kept: list[Path] = []  # what was read: deleted once the new recordings are published
    if rec_dir is not None:
        for p in plan.sources:
            if p.name == f"{plan.name}.mcap.part":  # free the name for the new recording
                numbers = [
                    int(q.name.rsplit(".", 1)[1])
                    for q in partial_files(rec_dir, plan.name)
                    if q != p
                ]
                p = p.rename(p.with_name(f"{p.name}.{1 + max(numbers, default=0)}"))
            kept.append(p)
        recorder = _recorder(rec_dir, plan.name, meta, evalset)
    chunks = [
        _Chunk(meta["policy"], meta["layout"], (i,), limits, rec_dir is not None) for i in missing
    ]
    played = iter(
        executor.map(
            _score_chunk,
            chunks,
            desc=None if quiet else f"{display_name(meta['policy'])} {meta['layout']}",
        )
    )
    logs: list[EpisodeLog] = []
    try:
        for i in range(n):
            if i in plan.recovered:
                log = plan.recovered[i]
            else:
                (log,) = next(played)
            if recorder is not None:
                recorder.add_episode(log)
            logs.append(log)
    except BaseException:
        if recorder is not None:
            recorder.abort()  # the .part files are finished, and kept for --resume
        raise
    finally:
        close = getattr(played, "close", None)
        if close is not None:
            close()
    if recorder is not None:
        recorder.close()  # publishes <run>.mcap and <run>.rrd
        for p in kept:
            if p.name != f"{plan.name}.mcap":  # (that one is the new recording now)
                p.unlink(missing_ok=True)
    return logs


def _recorder(rec_dir: Path, name: str, meta: dict[str, Any], evalset: EvalSet) -> Any:
    from benchmark.recording import RunRecorder

    return RunRecorder(rec_dir, name, meta, layout=evalset.layout)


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
