"""Re-checking a scored run from its folder: the files' digests, the fresh set's commitment, and
every recorded episode replayed on the core against its regenerated map.

Anyone can run it on a published run folder (``recallgrid verify OUT``): a fresh set's secret is
revealed in ``summary.json`` after the run, and must hash to the commitment written before it;
the maps are regenerated from it (or loaded from the committed public sets), each episode's
recorded actions are stepped through the rules again, and the summary recomputed from the replay
must equal the one published.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmark.envs.env import RecallGridEnv
from benchmark.recording.episode import EpisodeLog
from benchmark.scoring.evalsets import FRESH, EvalSet, commitment, fresh_evalset, load_evalset
from benchmark.scoring.metrics import summarize
from benchmark.scoring.results import file_sha256

# What a replay recomputes; the rest of a layout's summary (names, checksums) is compared as is.
SUMMARY_FIELDS = (
    "episodes",
    "success_rate",
    "low_success_rate",
    "rewards_per_episode",
    "speed_wrt_optimal",
    "mean_steps",
    "recalls_per_episode",
    "statuses",
)


@dataclass
class RunCheck:
    """What ``verify_run`` found: ``problems`` is empty for a run that checks out."""

    out: Path
    episodes: int = 0
    layouts: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems and self.episodes > 0


def replay_episode(env: RecallGridEnv, evalset: EvalSet, ep: EpisodeLog) -> EpisodeLog:
    """The episode a recording's actions give on the regenerated map, stepped by the core."""
    i = int(ep.meta["map_index"])
    m = evalset.maps[i]
    env.reset(options={"map": m})
    out = EpisodeLog(
        meta=dict(ep.meta),
        start_cell=m.start_cell,
        item_cells=m.item_cells.tolist(),
        item_types=m.item_types.tolist(),
        hidden_values=m.values.tolist(),
        optimal_length=evalset.optimal_lengths[i],
        status=ep.status,
        message=ep.message,
    )
    for a, g in zip(ep.actions, ep.subgoals, strict=True):
        _, reward, terminated, truncated, info = env.step(int(a))
        out.add_step(int(a), reward, g, info, int(env.state.pos[0]))
        if terminated or truncated:
            out.success = bool(terminated)
            break
    return out


def _evalset(doc: dict[str, Any], layout: str, n: int, check: RunCheck) -> EvalSet | None:
    kind = (doc.get("evalset") or {}).get("kind", "public")
    if kind != FRESH:
        return load_evalset(layout)
    secret_text = doc["evalset"].get("secret", "")
    if not secret_text.isdigit():
        check.problems.append("summary.json: field 'evalset.secret' is not revealed")
        return None
    secret = int(secret_text)
    committed = check.out / "commitment.json"
    published = json.loads(committed.read_text())["commitment"] if committed.exists() else None
    if commitment(secret) != doc["evalset"].get("commitment") or (
        published is not None and published != doc["evalset"]["commitment"]
    ):
        check.problems.append("the revealed secret does not hash to the commitment")
        return None
    return fresh_evalset(layout, secret, n)


def verify_run(out: Path | str) -> RunCheck:
    """Re-check a scored run folder (its recordings are needed: a ``--no-record`` run has none)."""
    from benchmark.policies.submission import display_name
    from benchmark.recording.reader import read_mcap

    check = RunCheck(Path(out))
    doc = json.loads((check.out / "summary.json").read_text())
    for rel, digest in (doc.get("files") or {}).items():
        path = check.out / rel
        if not path.exists():
            check.problems.append(f"{rel}: missing")
        elif file_sha256(path) != digest:
            check.problems.append(f"{rel}: SHA-256 differs from summary.json's")
    for layout, published in doc["layouts"].items():
        check.layouts.append(layout)
        rec = (
            check.out
            / "recordings"
            / f"{doc.get('name') or display_name(doc['policy'])}-{layout}.mcap"
        )
        if not rec.exists():
            check.problems.append(f"{rec}: no recording to replay")
            continue
        evalset = _evalset(doc, layout, int(published["episodes"]), check)
        if evalset is None:
            continue
        if evalset.sha256 != published.get("evalset_sha256"):
            check.problems.append(f"{layout}: the maps are not the evaluation set scored")
            continue
        _, episodes, truncated = read_mcap(rec, observations=False)
        if truncated:
            check.problems.append(f"{rec}: truncated")
        env = RecallGridEnv(evalset.layout)
        replayed = []
        for ep in episodes:
            again = replay_episode(env, evalset, ep)
            if again.rewards != ep.rewards or again.success != ep.success:
                check.problems.append(
                    f"{layout} map {ep.meta['map_index']}: the replay's rewards or success "
                    "differ from the recording's"
                )
            replayed.append(again.record())
        check.episodes += len(replayed)
        recomputed = summarize(replayed)
        for key in SUMMARY_FIELDS:
            if json.loads(json.dumps(recomputed[key])) != published.get(key):
                check.problems.append(
                    f"{layout}: {key} is {published.get(key)!r} in summary.json, "
                    f"{recomputed[key]!r} replayed"
                )
    return check
