"""The scorer: any submitted policy on the fixed evaluation sets, with the paper's metrics.

Episodes run one by one through the executor (local processes by default): each worker process
keeps its evaluation set, environment and policy process from one episode to the next. The
environment lives in the scorer's process and the policy in its own
(:mod:`benchmark.scoring.sandbox`), except the privileged optimal expert, which is handed the
map. Results go to ``OUT/summary.json`` and ``OUT/episodes.parquet``; recordings to
``OUT/recordings/``, written episode by episode in map order as they finish.

A killed run resumes from its recordings (:mod:`benchmark.scoring.resume`).
"""

from __future__ import annotations

import contextlib
import json
import random
import re
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from benchmark.executor import Executor, get_executor
from benchmark.maps.layouts import BUILTIN_LAYOUTS, LAYOUT_GROUPS
from benchmark.policies.submission import display_name, is_privileged, submission_sha256
from benchmark.recording.episode import EpisodeLog
from benchmark.scoring.evalsets import (
    EVAL_MAPS,
    FRESH,
    EvalSet,
    commitment,
    fresh_evalset,
    load_evalset,
    new_secret,
)
from benchmark.scoring.metrics import summarize
from benchmark.scoring.play import (
    Chunk,
    close_runners,
    failed_logs,
    open_submission,
    play_lockstep,
    score_chunk,
)
from benchmark.scoring.results import LayoutResult, versions, write_results
from benchmark.scoring.resume import Plan, ResumeError, partial_files, recover, run_meta, run_name
from benchmark.scoring.sandbox import Limits, PolicyFailure, PolicyProcess, readable_by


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
    sandbox: bool = True,
    evalset: str = "public",
    batch: bool = True,
    name: str | None = None,
    policy_args: dict[str, Any] | None = None,
    author: str | None = None,
    code_url: str | None = None,
    force: bool = False,
    executor: str | Executor | None = None,
) -> dict[str, Any]:
    """Score ``policy`` on the evaluation set of ``layout`` (or ``all``); returns the summary.

    With ``out`` the summary, a per-episode Parquet table and (if ``record``) the recordings are
    written there. ``resume`` continues a killed run from its recordings in ``out`` (see the
    module docstring); it raises :class:`ResumeError` if they are of another run, and so does a
    fresh run that finds an unfinished one there. Raises ``PolicyFailure`` if the submission
    cannot be loaded at all, ``SandboxUnavailable`` if the policy's sandbox cannot be set up
    here (``sandbox=False`` scores trusted local code without it; the summary says so).

    ``name`` names the run (its files and rows; default: the submission's short name),
    ``policy_args`` are keyword arguments for a factory; the summary records them with the
    submission's content hash and the optional ``author`` and ``code_url``. A folder that holds
    a finished run is refused (``ResumeError``) unless ``force`` or ``resume``.

    A policy with ``act_batch`` plays each layout's maps in lockstep through the batched core,
    one call a step for all of them (``batch=False``: map by map, as any other policy).

    ``evalset="fresh"`` plays maps drawn now from a secret: ``OUT/commitment.json`` holds its
    SHA-256 before the first episode, and the summary reveals the secret after the last, so
    that anyone can regenerate the maps and re-check every score (``recallgrid verify OUT``).

    ``executor`` names the backend that plays map-by-map policies (``local`` or ``ray``; None:
    ``$RECALLGRID_EXECUTOR``, else local); the results are the same with either. It may also be
    an executor the caller made (``get_executor``) and keeps open, so that several runs share
    its workers; the caller then closes it.
    """
    layouts = list(LAYOUT_GROUPS.get(layout, (layout,)))
    for lay in layouts:
        if lay not in BUILTIN_LAYOUTS:
            raise ValueError(
                f"unknown layout {lay!r}: expected one of {', '.join(BUILTIN_LAYOUTS)}, "
                f"{' or '.join(LAYOUT_GROUPS)}"
            )
    n = EVAL_MAPS if episodes is None else episodes
    if not 1 <= n <= EVAL_MAPS:
        raise ValueError(f"episodes must be within 1-{EVAL_MAPS}, got {n}")
    if resume and (out is None or not record):
        raise ValueError("resume continues from the recordings: it needs out and record=True")
    if evalset not in ("public", FRESH):
        raise ValueError(f"unknown evaluation set {evalset!r}: expected public or fresh")
    if resume and evalset == FRESH:
        raise ValueError("a fresh evaluation set cannot be resumed: its secret is not kept")
    limits = limits or Limits()
    out_dir = Path(out) if out is not None else None
    if name is not None and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}", name):
        raise ValueError(f"name {name!r}: expected letters, digits and . _ + - (a file name)")
    if out_dir is not None and (out_dir / "summary.json").exists() and not (force or resume):
        raise ResumeError(
            f"{out_dir / 'summary.json'}: this folder holds a finished run; pass --force to "
            "overwrite it, --resume to continue it, or score into another --out"
        )
    if out_dir is not None and resume and not force and (out_dir / "summary.json").exists():
        try:
            before = json.loads((out_dir / "summary.json").read_text())["policy"]
        except (OSError, ValueError, KeyError, TypeError):
            before = None
        if before != policy:
            raise ResumeError(
                f"{out_dir / 'summary.json'}: a finished run of {before!r}, not {policy!r}: "
                "--resume continues a run of the same submission; pass --force to replace it, "
                "or score into another --out"
            )
    if sandbox and out_dir is not None:
        inside = readable_by(policy, out_dir)
        if inside is not None:
            raise ValueError(
                f"out {out_dir}: inside the submission's folder {inside}, which the policy reads "
                "while it plays: score into a folder outside it"
            )
    rec_dir = out_dir / "recordings" if (record and out_dir is not None) else None
    fresh: tuple[int, int] | None = None
    if evalset == FRESH:
        secret = new_secret()
        fresh = (secret, n)
        evalsets = {lay: fresh_evalset(lay, secret, n) for lay in layouts}
        if out_dir is not None:  # published before any episode is played
            out_dir.mkdir(parents=True, exist_ok=True)
            note = {"evalset": FRESH, "commitment": commitment(secret), "episodes": n}
            (out_dir / "commitment.json").write_text(json.dumps(note, indent=2) + "\n")
    else:
        evalsets = {lay: load_evalset(lay) for lay in layouts}
    plans = {}
    for lay in layouts:  # every layout is checked before any is played
        meta = run_meta(policy, lay, evalsets[lay], n, limits, sandbox, policy_args)
        stem = run_name(policy, lay, name)
        plans[lay] = recover(rec_dir, stem, meta, resume) if rec_dir else Plan(stem, meta)
    isolation, runner = open_submission(policy, layouts[0], limits, sandbox, policy_args)
    if runner is not None and not (runner.batched and batch):
        runner.close()  # per-map play: each worker starts its own
        runner = None
    pool: Executor
    if executor is None or isinstance(executor, str):
        pool, owned = get_executor(workers, executor), True
    else:
        pool, owned = executor, False  # the caller's, shared with its other runs
    results = []
    try:
        for lay in layouts:
            logs = _run_layout(
                pool,
                plans[lay],
                evalsets[lay],
                rec_dir,
                limits,
                quiet,
                sandbox,
                fresh,
                runner,
            )
            summary = summarize([e.record() for e in logs])
            summary.update({"evalset": evalsets[lay].name, "evalset_sha256": evalsets[lay].sha256})
            results.append(LayoutResult(lay, summary, logs))
            failed = [e for e in logs if e.status != "ok"]
            if failed and not quiet:  # every message is in episodes.parquet; the first here
                first = failed[0]
                print(
                    f"{lay}: {len(failed)} of {len(logs)} episodes failed; map "
                    f"{first.meta['map_index']} ({first.status}): "
                    f"{first.message.strip().splitlines()[-1][:300] if first.message else ''}",
                    file=sys.stderr,
                )
    finally:
        if runner is not None:
            runner.close()
        if owned:
            pool.close()
        close_runners()  # the serial executor's, kept in this process
    doc = {
        "policy": policy,
        "name": name or display_name(policy),
        "submission": {
            "spec": policy,
            "sha256": submission_sha256(policy),
            "args": policy_args or {},
            "author": author,
            "code_url": code_url,
        },
        "privileged": is_privileged(policy),
        "isolation": isolation,
        "evalset": (
            {"kind": FRESH, "commitment": commitment(fresh[0]), "secret": str(fresh[0])}
            if fresh is not None
            else {"kind": "public"}
        ),
        "versions": versions(),
        "layouts": {r.layout: r.summary for r in results},
    }
    if out_dir is not None:
        names = [plans[lay].name for lay in layouts] if rec_dir is not None else []
        write_results(out_dir, doc, results, names)
    return doc


def _run_layout(
    executor: Any,
    plan: Plan,
    evalset: EvalSet,
    rec_dir: Path | None,
    limits: Limits,
    quiet: bool,
    sandbox: bool,
    fresh: tuple[int, int] | None = None,
    runner: PolicyProcess | None = None,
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
    opening: Future | None = None  # the recorder, being set up while the first maps play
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
        # Setting up the writers (importing rerun, foxglove) takes seconds: play meanwhile.
        opening = _SETUP.submit(_recorder, rec_dir, plan.name, meta, evalset)
    # Played in an order drawn afresh for every run, so that no policy can tell a map by its
    # place in the run; recorded and reported in map order all the same.
    random.SystemRandom().shuffle(missing)
    keep = rec_dir is not None
    args = json.dumps(meta.get("args", {}), sort_keys=True)
    chunks = [
        Chunk(meta["policy"], meta["layout"], (i,), limits, keep, sandbox, fresh, args)
        for i in missing
    ]
    if runner is not None and missing:  # a batched policy: every missing map at once
        try:
            if runner.layout != meta["layout"] or not runner.alive:
                runner.switch(meta["layout"])
            lockstep = play_lockstep(runner, evalset, missing, chunks[0])
        except PolicyFailure as e:  # it loads for one layout and fails for this one
            lockstep = failed_logs(evalset, missing, chunks[0], e)
        played: Any = iter([[log] for log in lockstep])
    else:
        desc = None if quiet else f"{plan.name}"
        played = _played(executor, chunks, evalset, desc)
    logs: list[EpisodeLog] = []
    waiting = dict(plan.recovered)  # map index -> episode, until its turn in map order
    recorder = None
    try:
        for i in range(n):
            while i not in waiting:
                (log,) = next(played)
                waiting[log.meta["map_index"]] = log
            log = waiting.pop(i)
            if opening is not None:
                recorder = recorder or opening.result()
                recorder.add_episode(log)
            logs.append(log)
    except BaseException:
        if opening is not None:
            with contextlib.suppress(Exception):
                (recorder or opening.result()).abort()  # finished, kept for --resume
        raise
    finally:
        close = getattr(played, "close", None)
        if close is not None:
            close()
    if opening is not None:
        recorder = recorder or opening.result()
        recorder.close()  # publishes <run>.mcap and <run>.rrd
        for p in kept:
            if p.name != f"{plan.name}.mcap":  # (that one is the new recording now)
                p.unlink(missing_ok=True)
    return logs


def _played(executor: Any, chunks: list[Chunk], evalset: EvalSet, desc: str | None) -> Any:
    """Each chunk's logs, in order. A worker of the pool that dies (``BrokenProcessPool``) costs
    the chunk in flight, whose episodes come back as ``error``; the pool is started afresh for
    the rest, so the run goes on."""
    todo = list(chunks)
    while todo:
        try:
            for logs in executor.map(score_chunk, list(todo), desc=desc):  # a copy: popped below
                todo.pop(0)
                yield logs
        except BrokenProcessPool as e:
            lost = todo.pop(0)
            yield failed_logs(evalset, lost.indices, lost, RuntimeError(f"a worker died ({e})"))
            executor.close()  # the next map starts a new pool


_SETUP = ThreadPoolExecutor(1, thread_name_prefix="recallgrid-recorder")


def _recorder(rec_dir: Path, name: str, meta: dict[str, Any], evalset: EvalSet) -> Any:
    from benchmark.recording import RunRecorder

    return RunRecorder(rec_dir, name, meta, layout=evalset.layout)
