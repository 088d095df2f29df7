"""Resuming a killed scoring run from its recordings.

A killed run leaves ``recordings/<run>.mcap.part`` (and ``.rrd.part``) holding every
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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from benchmark.policies.submission import display_name
from benchmark.recording.episode import EpisodeLog
from benchmark.scoring.evalsets import EvalSet
from benchmark.scoring.results import versions
from benchmark.scoring.sandbox import Limits


class ResumeError(ValueError):
    """Partial recordings that cannot be resumed, or that are in the way of a fresh run."""


RESUME_FIELDS = (
    "policy",
    "layout",
    "evalset",
    "evalset_sha256",
    "episodes",
    "limits",
    "sandbox",
    "args",
)


def run_meta(
    policy: str,
    layout: str,
    evalset: EvalSet,
    episodes: int,
    limits: Limits,
    sandbox: bool = True,
    args: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """What a run's recordings say about it (their ``run_meta``); resuming compares it."""
    return {
        "policy": policy,
        "layout": layout,
        "evalset": evalset.name,
        "evalset_sha256": evalset.sha256,
        "episodes": episodes,
        "limits": asdict(limits),
        "sandbox": sandbox,
        "args": args or {},
        "versions": versions(),
    }


def run_name(policy: str, layout: str, name: str | None = None) -> str:
    """The file name stem of a run's recordings: the run's name (default: the submission's
    short name) and the layout."""
    return f"{name or display_name(policy)}-{layout}"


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
class Plan:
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


def recover(rec_dir: Path, name: str, meta: dict[str, Any], resume: bool) -> Plan:
    """Read (``resume``) or refuse (not ``resume``) what an earlier run left of this one."""
    from benchmark.recording import read_mcap

    plan = Plan(name, meta)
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
        plan = Plan(name, meta)
    for src in ([final] if final.exists() else []) + parts:  # written anew from these
        theirs, episodes, _ = read_mcap(src)
        _check_source(src, theirs, meta)
        _add_recovered(plan, src, episodes)
    return plan


def _add_recovered(plan: Plan, src: Path, episodes: list[EpisodeLog]) -> None:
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
