"""A run's identity: its name, the factory's arguments, the submission's content hash, and a
finished run that is never overwritten without being asked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmark.policies.submission import submission_sha256
from benchmark.scoring import ResumeError, score

KW = {"episodes": 2, "workers": 1, "record": False, "quiet": True}
FACTORY = """
from benchmark.experts import GreedyExpert, RandomPolicy

def factory(layout, kind="greedy", seed=0):
    return GreedyExpert(layout) if kind == "greedy" else RandomPolicy(layout, seed=seed)
"""


@pytest.fixture
def submission(tmp_path: Path) -> str:
    folder = tmp_path / "sub"
    folder.mkdir()
    (folder / "two_models.py").write_text(FACTORY)
    return f"{folder / 'two_models.py'}:factory"


def test_run__name_args_author_and_hash_are_in_the_summary(submission: str, tmp_path: Path):
    doc = score(
        submission,
        "cross",
        out=tmp_path / "a",
        name="rand-7",
        policy_args={"kind": "random", "seed": 7},
        author="A. Tester",
        code_url="https://example.org/x",
        **KW,
    )
    saved = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert saved["name"] == doc["name"] == "rand-7"
    sub = saved["submission"]
    assert sub["args"] == {"kind": "random", "seed": 7} and sub["author"] == "A. Tester"
    assert sub["code_url"] == "https://example.org/x"
    assert sub["sha256"] == submission_sha256(submission) and len(sub["sha256"]) == 64
    assert saved["layouts"]["cross"]["success_rate"] == 0.0  # the random model, not greedy
    greedy = score(submission, "cross", name="greedy-one", **KW)
    assert greedy["layouts"]["cross"]["success_rate"] == 1.0  # one file, two models


def test_run__the_hash_follows_the_content(submission: str):
    before = submission_sha256(submission)
    path = Path(submission.rpartition(":")[0])
    path.write_text(path.read_text() + "\n# changed\n")
    assert submission_sha256(submission) != before
    assert submission_sha256("greedy") is None


def test_run__a_finished_run_is_not_overwritten(tmp_path: Path):
    score("greedy", "cross", out=tmp_path, **KW)
    with pytest.raises(ResumeError, match="--force"):
        score("greedy", "cross", out=tmp_path, **KW)
    assert score("greedy", "cross", out=tmp_path, force=True, **KW)["name"] == "greedy"


def test_run__bad_names_and_arguments_are_refused(submission: str):
    with pytest.raises(ValueError, match="name"):
        score("greedy", "cross", name="../escape", **KW)
    from benchmark.scoring import PolicyFailure

    with pytest.raises(PolicyFailure, match="policy-arg"):
        score("greedy", "cross", policy_args={"x": 1}, **KW)
    with pytest.raises(PolicyFailure, match="unexpected keyword"):
        score(submission, "cross", policy_args={"colour": "red"}, **KW)
