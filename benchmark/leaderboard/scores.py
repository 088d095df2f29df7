"""Score files: the committed scorer summaries, checked and gathered (the trained baselines' seeds
grouped by method).

A score file is a scorer ``summary.json``. The leaderboard takes one only if it is a full,
current, isolated run: every layout it holds scored on all 160 maps of the committed evaluation
set (its checksum), by this version of recallgrid, in the sandbox (only the privileged built-in
reference plays outside it), and, at the top of the folder, on all four layouts. A fresh-set
file (``fresh/``) must reveal the secret its commitment was made to.
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path
from typing import Any

METRICS = ("success_rate", "low_success_rate", "rewards_per_episode", "speed_wrt_optimal")
# The paper's row order (baselines.methods names).
BASELINE_ORDER = ("base", "cql", "cql-star", "cql-r", "cql-star-r", "ip", "ip-mr", "rh-mr", "rl2")
BASELINE_FILE = re.compile(r"(?P<layout>[a-z_]+(?:-v[0-9]+)?)-seed(?P<seed>[0-9]+)\.json")


class ScoreFileError(ValueError):
    """A score file the leaderboard refuses; the message names the file and the reason."""


def score_files(scores_dir: Path) -> list[Path]:
    """The score files of a folder: ``*.json``, ``fresh/*.json``, ``baselines/*/*.json``."""
    return [
        *sorted(scores_dir.glob("*.json")),
        *sorted(scores_dir.glob("fresh/*.json")),
        *sorted(scores_dir.glob("baselines/*/*.json")),
    ]


def load_scores(scores_dir: Path) -> list[dict[str, Any]]:
    """Every score file (a scorer ``summary.json``) in ``scores_dir``, by file name, each with
    its fresh-set run under ``fresh`` if ``scores_dir/fresh/`` has one of the same name; then the
    trained baselines of ``scores_dir/baselines/<method>/<layout>-seed<S>.json``, one entry per
    method with the per-seed summaries of each layout under ``seeds``.

    Raises :class:`ScoreFileError` (naming the file and the reason) before anything is
    returned if there is no score file or any one of them is refused (see the module)."""
    if not score_files(scores_dir):
        raise ScoreFileError(
            f"{scores_dir}: no score files (*.json, fresh/*.json, baselines/*/*.json)"
        )
    docs = []
    for path in sorted(scores_dir.glob("*.json")):
        doc = check_score_file(path, "submission")
        doc.setdefault("method", path.stem)
        fresh = scores_dir / "fresh" / path.name  # the same submission on a fresh set
        if fresh.exists():
            doc["fresh"] = check_score_file(fresh, "fresh")
        docs.append(doc)
    for path in sorted(scores_dir.glob("fresh/*.json")):
        if not (scores_dir / path.name).exists():
            raise ScoreFileError(
                f"{path}: no public-set score file {scores_dir / path.name} of the same name "
                "(a fresh-set run is shown beside its submission's row)"
            )
    order = {name: i for i, name in enumerate(BASELINE_ORDER)}
    folders = sorted(
        (p for p in (scores_dir / "baselines").glob("*") if p.is_dir()),
        key=lambda p: (order.get(p.name, len(order)), p.name),
    )
    for folder in folders:
        seeds: dict[str, list[dict[str, Any]]] = {}
        label = folder.name
        for path in sorted(folder.glob("*.json")):
            doc = check_score_file(path, "baseline")
            label = doc.get("method", label)
            for lay, summary in doc["layouts"].items():
                seeds.setdefault(lay, []).append(summary)
        if seeds:
            docs.append({"method": label, "seeds": seeds, "layouts": {}})
    return docs


def check_score_file(path: Path, role: str) -> dict[str, Any]:
    """The score file at ``path``, read and checked as a ``role`` file: ``submission`` (a
    top-level row: all four layouts), ``fresh`` (its fresh-set run) or ``baseline`` (one seed
    of a trained baseline: the layout its name gives). Raises :class:`ScoreFileError`."""
    import benchmark
    from benchmark.maps.layouts import BUILTIN_LAYOUTS, split_key, version_layouts
    from benchmark.policies.submission import is_privileged
    from benchmark.scoring.evalsets import EVAL_MAPS, FRESH, commitment, evalset_name

    def refuse(reason: str) -> ScoreFileError:
        return ScoreFileError(f"{path}: {reason}")

    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise refuse(f"not a score file: {e}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("layouts"), dict):
        raise refuse("not a score file: no 'layouts' object (expected a summary.json)")
    layouts = doc["layouts"]
    if not layouts:
        raise refuse("no layout scored ('layouts' is empty)")
    version = (doc.get("versions") or {}).get("recallgrid")
    if version != benchmark.__version__:
        raise refuse(
            f"scored with recallgrid {version}, not the current {benchmark.__version__}; "
            "re-score it with this version"
        )
    privileged = doc.get("privileged")
    if privileged is not False and privileged is not True:
        raise refuse(f"'privileged' is {privileged!r}, expected true or false")
    if privileged and not is_privileged(str(doc.get("policy"))):
        raise refuse(
            f"claims 'privileged' but its policy {doc.get('policy')!r} is no privileged built-in"
        )
    if not privileged and is_privileged(str(doc.get("policy"))):
        raise refuse(f"policy {doc.get('policy')!r} reads hidden values: 'privileged' must be true")
    isolation = doc.get("isolation")
    if not privileged:
        if not isinstance(isolation, dict):
            raise refuse("no 'isolation' record (scored by an older scorer); re-score it")
        if isolation.get("sandbox") is not True:
            raise refuse(
                "scored without the sandbox (isolation.sandbox is not true; --no-sandbox is "
                "for trusted local code, not for the leaderboard)"
            )
    kind = (doc.get("evalset") or {}).get("kind")
    want_kind = FRESH if role == "fresh" else "public"
    if kind != want_kind:
        where = "fresh/" if role == "fresh" else "the public-set folders"
        raise refuse(f"evalset.kind is {kind!r}, expected {want_kind!r} in {where}")
    if role == "fresh":
        secret, promised = doc["evalset"].get("secret"), doc["evalset"].get("commitment")
        try:
            revealed = commitment(int(str(secret)))
        except ValueError:
            raise refuse(f"evalset.secret {secret!r} is not a revealed secret") from None
        if revealed != promised:
            raise refuse("evalset.secret does not hash to evalset.commitment")
    versions = {split_key(lay)[1] for lay in layouts}
    if len(versions) > 1:
        raise refuse("holds layouts of several versions (a page shows one version)")
    if role == "submission":
        (version,) = versions
        lacking = [lay for lay in version_layouts(version) if lay not in layouts]
        if lacking:
            flag = "all" if version == 0 else f"all-v{version}"
            raise refuse(
                f"lacks the layouts {', '.join(lacking)} (a leaderboard row is scored on all "
                f"four of its version: --layout {flag})"
            )
    if role == "baseline":
        m = BASELINE_FILE.fullmatch(path.name)
        if m is None or m["layout"] not in BUILTIN_LAYOUTS:
            raise refuse("expected the name <layout>-seed<S>.json")
        if sorted(layouts) != [m["layout"]]:
            raise refuse(f"holds the layouts {', '.join(sorted(layouts))}, not {m['layout']} only")
        if doc.get("seed", int(m["seed"])) != int(m["seed"]):
            raise refuse(f"seed is {doc.get('seed')!r}, not the {m['seed']} of its name")
    for lay, s in layouts.items():
        if lay not in BUILTIN_LAYOUTS:
            raise refuse(f"unknown layout {lay!r} (expected {', '.join(BUILTIN_LAYOUTS)})")
        if not isinstance(s, dict):
            raise refuse(f"layouts.{lay} is not an object")
        n = s.get("episodes")
        if not isinstance(n, int) or n < EVAL_MAPS:
            raise refuse(
                f"layouts.{lay}: scored on {n} maps, fewer than the {EVAL_MAPS} of the "
                "evaluation set (score without --episodes)"
            )
        for key in (*METRICS, *(f"{k}_ci" for k in METRICS)):
            if key not in s:
                raise refuse(f"layouts.{lay} has no {key!r}")
        if role == "fresh":
            want = f"{FRESH}-{evalset_name(lay)}"
            if s.get("evalset") != want:
                raise refuse(f"layouts.{lay}.evalset is {s.get('evalset')!r}, expected {want!r}")
            continue
        if s.get("evalset") != evalset_name(lay) or s.get("evalset_sha256") != _public_sha256(lay):
            raise refuse(
                f"layouts.{lay}: scored on {s.get('evalset')} with checksum "
                f"{str(s.get('evalset_sha256'))[:12]}…, not the committed {evalset_name(lay)} "
                f"({_public_sha256(lay)[:12]}…); re-score it"
            )
    return doc


@functools.cache
def _public_sha256(layout: str) -> str:
    from benchmark.scoring import load_evalset

    return load_evalset(layout).sha256


def page_layouts(scores: list[dict[str, Any]]) -> tuple[str, ...]:
    """The layouts of the version the checked score files hold (one version a page)."""
    from benchmark.maps.layouts import split_key, version_layouts

    held = {lay for d in scores for lay in (*d["layouts"], *d.get("seeds", {}))}
    versions = sorted({split_key(lay)[1] for lay in held})
    if len(versions) != 1:
        raise ScoreFileError(
            f"score files of the versions {versions}: a page shows one (-v0 in "
            "leaderboard/scores/, -v1 in leaderboard/scores/v1/)"
        )
    return version_layouts(versions[0])


def seed_stats(summaries: list[dict[str, Any]], key: str) -> tuple[float, float] | None:
    """(mean, std) of one metric over seeds (None if no seed has it)."""
    vals = [s[key] for s in summaries if s.get(key) is not None]
    if not vals:
        return None
    mean = sum(vals) / len(vals)
    std = (sum((v - mean) ** 2 for v in vals) / len(vals)) ** 0.5
    return mean, std
