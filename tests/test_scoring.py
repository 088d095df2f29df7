"""Evaluation sets, the scorer's metrics, and its isolation of submitted policies."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from benchmark import evalsets
from benchmark.cli import main
from benchmark.evalsets import EvalSetError, build_evalset_text, data_dir, load_evalset
from benchmark.layouts import LAYOUT_NAMES
from benchmark.leaderboard import load_scores, render
from benchmark.sandbox import Limits, PolicyFailure
from benchmark.scoring import score

ROOT = Path(__file__).parent.parent
BAD = Path(__file__).parent / "policies" / "bad.py"
FAST = Limits(step_timeout=2.0, episode_timeout=20.0, memory_mb=1024)


def _score_one(factory, layout, out):
    """The episode row of one episode of a test policy from tests/policies/bad.py."""
    score(
        f"{BAD}:{factory}",
        layout,
        out=out,
        episodes=1,
        workers=1,
        limits=FAST,
        record=False,
        quiet=True,
    )
    return pq.read_table(out / "episodes.parquet").to_pylist()[0]


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_evalset__regenerates_to_the_committed_file(name):
    committed = (data_dir() / f"{name}-v0.json").read_text()
    assert build_evalset_text(name) == committed
    e = load_evalset(name)
    assert len(e.maps) == 160
    assert all(m.seed >= evalsets.EVAL_SEED_BASE for m in e.maps)


def test_evalset__a_tampered_file_is_refused(tmp_path):
    for f in data_dir().iterdir():
        shutil.copy(f, tmp_path / f.name)
    p = tmp_path / "cross-v0.json"
    p.write_text(p.read_text().replace('"values":[', '"values":[1,', 1))
    with pytest.raises(EvalSetError, match="does not match"):
        load_evalset("cross", tmp_path)


def test_score__greedy_and_optimal_figures(tmp_path):
    doc = score("greedy", "unbalanced_cross", out=tmp_path, workers=1, record=False, quiet=True)
    s = doc["layouts"]["unbalanced_cross"]
    assert s["success_rate"] == 1.0
    # four equidistant arms, jackpot drawn at random: mean of 1, 1/3, 1/5, 1/7 ~ 0.42
    lo, hi = s["speed_wrt_optimal_ci"]
    assert lo < 0.419 < hi
    opt = score("optimal", "cross", workers=1, record=False, quiet=True)["layouts"]["cross"]
    assert opt["speed_wrt_optimal"] == 1.0 and opt["success_rate"] == 1.0
    table = pq.read_table(tmp_path / "episodes.parquet")
    assert table.num_rows == 160
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (
        summary["layouts"]["unbalanced_cross"]["evalset_sha256"]
        == load_evalset("unbalanced_cross").sha256
    )


@pytest.mark.parametrize(
    ("factory", "status", "words"),
    [
        ("raises", "error", "boom"),
        ("hangs", "timeout", "more than"),
        ("exits", "error", "died"),
        ("hog", "error", "MemoryError"),
        ("returns_float", "invalid", "invalid action"),
        ("returns_none", "invalid", "invalid action"),
        ("returns_bool", "invalid", "invalid action"),
        ("returns_array", "invalid", "invalid action"),
        ("returns_string", "invalid", "invalid action"),
        ("returns_big", "invalid", "invalid action"),
    ],
)
def test_score__a_failing_policy_fails_its_episodes_and_the_run_goes_on(factory, status, words):
    limits = Limits(step_timeout=1.0, episode_timeout=5.0, memory_mb=1024)
    doc = score(
        f"{BAD}:{factory}", "cross", episodes=2, workers=1, limits=limits, record=False, quiet=True
    )
    s = doc["layouts"]["cross"]
    assert s["statuses"][status] == 2 and s["success_rate"] == 0.0


def test_score__failure_messages_are_kept(tmp_path):
    row = _score_one("raises", "cross", tmp_path)
    assert row["status"] == "error" and "boom" in row["message"]


@pytest.mark.parametrize(
    "spec", [f"{BAD}:broken_factory", f"{BAD}:nothing", "no.such.module:f", "bogus"]
)
def test_score__an_unloadable_submission_is_refused(spec):
    with pytest.raises(PolicyFailure):
        score(spec, "cross", episodes=1, workers=1, limits=FAST, record=False, quiet=True)
    assert (
        main(
            ["score", spec, "--layout", "cross", "--episodes", "1", "--workers", "1", "--no-record"]
        )
        == 2
    )


def test_isolation__a_snooping_policy_sees_nothing_hidden(tmp_path):
    row = _score_one("snoop", "maze", tmp_path)
    assert row["status"] == "ok", row["message"]  # it found nothing to report


def test_leaderboard__is_up_to_date_with_the_score_files():
    expected = render(load_scores(ROOT / "leaderboard" / "scores"))
    assert (ROOT / "LEADERBOARD.md").read_text() == expected, "run `recallgrid leaderboard`"
