"""Evaluation sets, the scorer's metrics, its isolation of submitted policies, and resuming."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from test_recording import rrd_rows

from benchmark.cli import main
from benchmark.leaderboard import load_scores, render
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout
from benchmark.recording import RunRecorder, read_mcap
from benchmark.scoring import ResumeError, evalsets, run_meta, score
from benchmark.scoring.evalsets import EvalSetError, build_evalset_text, data_dir, load_evalset
from benchmark.scoring.sandbox import Limits, PolicyFailure, PolicyProcess

ROOT = Path(__file__).parent.parent
BAD = Path(__file__).parent / "policies" / "bad.py"
INTERRUPT = f"{Path(__file__).parent / 'policies' / 'interrupt.py'}:interrupting"
RERUN = str(Path(sys.executable).with_name("rerun"))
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
    """Both pages: -v1's (the main one) and the archived -v0's."""
    from benchmark.leaderboard import PAGES

    for scores, page in PAGES:
        expected = render(load_scores(ROOT / scores))
        assert (ROOT / page).read_text() == expected, f"{page}: run `recallgrid leaderboard`"


# ---------------------------------------------------------------------------------------------
# Resuming a killed run

# The scorer as a process of its own that the test policy can kill: it tells the policy its pid.
SCORER = """
import os, sys
os.environ["RECALLGRID_TEST_SCORER_PID"] = str(os.getpid())
from benchmark.cli import main
sys.exit(main(sys.argv[1:]))
"""


def without_rrd_digests(doc):
    """A summary without its Rerun files' digests: a Rerun file is never the same bytes twice
    (its rows carry fresh ids)."""
    files = {k: v for k, v in doc.get("files", {}).items() if not k.endswith(".rrd")}
    return {**doc, "files": files}


def _cli(tmp, out, layout, n, workers, *flags, kill_at=-1, played="played"):
    """Run ``recallgrid score`` of the interrupting policy in a new session; its exit code."""
    env = dict(
        os.environ,
        RECALLGRID_TEST_PLAYED=str(tmp / played),
        RECALLGRID_TEST_KILL_AT=str(kill_at),
        RECALLGRID_TEST_MARKER=str(tmp / "killed"),
    )
    argv = [sys.executable, "-c", SCORER, "score", INTERRUPT, "--layout", layout]
    argv += ["--episodes", str(n), "--workers", str(workers), "--out", str(out), "--no-sandbox"]
    argv += flags
    log = tmp / f"{played}.log"
    with open(log, "wb") as f:  # a file, not a pipe: the orphans of a killed scorer hold it
        p = subprocess.Popen(
            argv, env=env, cwd=ROOT, start_new_session=True, stdout=f, stderr=subprocess.STDOUT
        )
        try:
            p.wait(timeout=300)
        finally:  # a killed scorer leaves its pool workers and policy processes behind
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
    return p.returncode, log.read_text()


def _played(path):
    return [int(line.split()[1]) for line in path.read_text().splitlines()] if path.exists() else []


def _same_outputs(a, b, name):
    """Two score folders hold the same results and recordings (a Rerun file is never the same
    bytes twice: its rows carry fresh ids, so their digests are left out)."""

    def summary(folder):
        return without_rrd_digests(json.loads((folder / "summary.json").read_text()))

    assert summary(a) == summary(b)
    rows_a = pq.read_table(a / "episodes.parquet").to_pylist()
    assert rows_a == pq.read_table(b / "episodes.parquet").to_pylist()
    meta_a, eps_a, trunc_a = read_mcap(a / "recordings" / f"{name}.mcap")
    meta_b, eps_b, trunc_b = read_mcap(b / "recordings" / f"{name}.mcap")
    assert meta_a == meta_b and not trunc_a and not trunc_b
    assert (
        [e.record() for e in eps_a]
        == [e.record() for e in eps_b]
        == [{k: v for k, v in r.items() if k != "policy"} for r in rows_a]
    )
    for x, y in zip(eps_a, eps_b, strict=True):
        assert x.actions == y.actions and x.inventory == y.inventory and x.meta == y.meta
        assert len(x.observations) == len(y.observations) == len(x.actions) + 1
        for ox, oy in zip(x.observations, y.observations, strict=True):
            assert all(np.array_equal(ox[k], oy[k]) and ox[k].dtype == oy[k].dtype for k in ox)
    # The MCAP writer is deterministic (synthetic log times): the files are the same bytes.
    assert (a / "recordings" / f"{name}.mcap").read_bytes() == (
        b / "recordings" / f"{name}.mcap"
    ).read_bytes()
    assert rrd_rows(a / "recordings" / f"{name}.rrd") == rrd_rows(b / "recordings" / f"{name}.rrd")
    assert sorted(p.name for p in (a / "recordings").iterdir()) == [f"{name}.mcap", f"{name}.rrd"]


def test_resume__a_killed_run_resumes_to_what_a_clean_run_writes(tmp_path):
    """One worker: the policy kills the scorer (SIGKILL) at the start of map 3 of 8. Maps are
    played in a shuffled order and recorded in map order: what is recorded is the run of maps
    0, 1, ... that had all finished."""
    out, clean, name = tmp_path / "run", tmp_path / "clean", "interrupt-cross"
    rc, text = _cli(tmp_path, out, "cross", 8, 1, kill_at=3, played="played1")
    assert rc == -signal.SIGKILL, text
    played = _played(tmp_path / "played1")
    assert played[-1] == 3 and len(set(played)) == len(played)
    k = min(set(range(8)) - set(played[:-1]))  # the first map that had not finished
    part = out / "recordings" / f"{name}.mcap.part"
    assert part.exists() and not (out / "recordings" / f"{name}.mcap").exists()
    meta, recovered, truncated = read_mcap(part)
    assert [e.meta["map_index"] for e in recovered] == list(range(k))
    assert meta["episodes"] == 8 and meta["policy"] == INTERRUPT

    # Without --resume the unfinished run is refused, not mixed in nor overwritten.
    rc, text = _cli(tmp_path, out, "cross", 8, 1, played="played2")
    assert rc == 2 and "--resume" in text and f"{name}.mcap.part" in text.replace("\n", "")
    assert not (tmp_path / "played2").exists() and part.exists()
    assert not (out / "summary.json").exists()

    rc, text = _cli(tmp_path, out, "cross", 8, 1, "--resume", played="played3")
    assert rc == 0, text
    assert sorted(_played(tmp_path / "played3")) == list(range(k, 8))  # only the missing maps
    assert k == 0 or f"{k} of 8 episodes recovered" in text

    rc, text = _cli(tmp_path, clean, "cross", 8, 1, played="played4")
    assert rc == 0, text
    _same_outputs(out, clean, name)
    for f in (f"{name}.rrd", f"{name}.mcap"):
        check = subprocess.run(
            [
                RERUN,
                "rrd" if f.endswith("rrd") else "mcap",
                "verify" if f.endswith("rrd") else "check",
                str(out / "recordings" / f),
            ],
            capture_output=True,
        )
        assert check.returncode == 0, check.stderr

    # Resuming a finished run plays nothing and changes nothing.
    before = (out / "recordings" / f"{name}.mcap").read_bytes()
    rc, text = _cli(tmp_path, out, "cross", 8, 1, "--resume", played="played5")
    assert rc == 0, text
    assert not (tmp_path / "played5").exists()
    assert (out / "recordings" / f"{name}.mcap").read_bytes() == before
    _same_outputs(out, clean, name)


def _recorded(rec_dir, name):
    """The map indices in a run's unfinished MCAP files."""
    files = [p for p in rec_dir.iterdir() if p.name.startswith(f"{name}.mcap.part")]
    return {e.meta["map_index"] for p in files for e in read_mcap(p)[1]}


def test_resume__two_workers_killed_twice(tmp_path):
    """Two workers, killed twice (once while resuming): no map that was recorded is replayed."""
    out, clean, name = tmp_path / "run", tmp_path / "clean", "interrupt-maze"
    rc, text = _cli(tmp_path, out, "maze", 12, 2, kill_at=5, played="played1")
    assert rc == -signal.SIGKILL, text
    first = _recorded(out / "recordings", name)
    assert first == set(range(len(first))) and len(first) <= 5  # recorded in map order
    (tmp_path / "killed").unlink()  # arm the kill again, for map 9
    rc, text = _cli(tmp_path, out, "maze", 12, 2, "--resume", kill_at=9, played="played2")
    assert rc == -signal.SIGKILL, text
    assert 9 in _played(tmp_path / "played2") and not set(_played(tmp_path / "played2")) & first
    second = _recorded(out / "recordings", name)  # in .mcap.part.1 and the new .mcap.part
    assert second >= first and 9 not in second
    rc, text = _cli(tmp_path, out, "maze", 12, 2, "--resume", played="played3")
    assert rc == 0, text
    assert sorted(_played(tmp_path / "played3")) == sorted(set(range(12)) - second)
    rc, text = _cli(tmp_path, clean, "maze", 12, 2, played="played4")
    assert rc == 0, text
    _same_outputs(out, clean, name)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("policy", "random"),
        ("layout", "maze"),
        ("evalset_sha256", "0" * 64),
        ("episodes", 5),
        ("limits", {"step_timeout": 1.0}),
    ],
)
def test_resume__refuses_another_runs_recordings(tmp_path, field, value):
    evalset = load_evalset("cross")
    meta = run_meta("greedy", "cross", evalset, 3, FAST)
    meta[field] = value
    rec = RunRecorder(tmp_path / "recordings", "greedy-cross", meta, layout=load_layout("cross"))
    rec.abort()  # an unfinished run: greedy-cross.mcap.part
    with pytest.raises(ResumeError, match=rf"greedy-cross\.mcap\.part: run_meta field '{field}'"):
        score(
            "greedy",
            "cross",
            out=tmp_path,
            episodes=3,
            workers=1,
            limits=FAST,
            resume=True,
            quiet=True,
        )
    with pytest.raises(ResumeError, match=r"greedy-cross\.mcap\.part: an unfinished run"):
        score("greedy", "cross", out=tmp_path, episodes=3, workers=1, limits=FAST, quiet=True)
    assert not (tmp_path / "summary.json").exists()


def test_resume__needs_the_recordings(tmp_path):
    with pytest.raises(ValueError, match="resume"):
        score("greedy", "cross", out=tmp_path, episodes=1, workers=1, record=False, resume=True)
    assert main(["score", "greedy", "--layout", "cross", "--resume"]) == 2


def test_resume__a_published_run_missing_its_rrd_is_rewritten_without_playing(
    tmp_path, monkeypatch
):
    from benchmark.scoring import scorer

    kw = {"episodes": 3, "workers": 1, "limits": FAST, "quiet": True, "batch": False}
    doc = score("greedy", "cross", out=tmp_path, **kw)
    rec = tmp_path / "recordings"
    mcap, rrd = (rec / "greedy-cross.mcap").read_bytes(), rrd_rows(rec / "greedy-cross.rrd")
    (rec / "greedy-cross.rrd").unlink()

    def no_play(chunk):
        raise AssertionError(f"played {chunk.indices}")

    monkeypatch.setattr(scorer, "score_chunk", no_play)
    again = score("greedy", "cross", out=tmp_path, resume=True, **kw)
    assert without_rrd_digests(again) == without_rrd_digests(doc)
    assert (rec / "greedy-cross.mcap").read_bytes() == mcap
    assert rrd_rows(rec / "greedy-cross.rrd") == rrd
    assert sorted(p.name for p in rec.iterdir()) == ["greedy-cross.mcap", "greedy-cross.rrd"]
    with pytest.raises(AssertionError, match="played"):  # and a fresh run does play
        score("greedy", "cross", out=tmp_path, force=True, **kw)


def test_policy_process__switches_layout_without_a_new_process():
    from benchmark.core.observation import observe
    from benchmark.core.rules import init_state
    from benchmark.experts import GreedyExpert

    proc = PolicyProcess("greedy", "maze", Limits())
    try:
        pid = proc._proc.pid
        proc.switch("cross")
        assert proc._proc.pid == pid and proc.alive
        layout = load_layout("cross")
        m = load_evalset("cross").maps[0]
        obs = {k: v[0] for k, v in observe(init_state(layout, [m])).items()}
        proc.reset(obs, 5.0)
        action, subgoal = proc.act(obs, 5.0)
        expert = GreedyExpert(layout)
        assert action == expert.act(obs) and subgoal == expert.subgoal()
        with pytest.raises(PolicyFailure, match=r"no layout named .no_such_layout."):
            proc.switch("no_such_layout")
        assert not proc.alive
    finally:
        proc.close()


def test_resume__refuses_to_replace_a_finished_run_of_another_submission(tmp_path, capsys):
    score("greedy", "cross", out=tmp_path, episodes=2, workers=1, quiet=True)
    before = (tmp_path / "summary.json").read_bytes()
    with pytest.raises(ResumeError, match=r"a finished run of 'greedy', not 'random'"):
        score("random", "cross", out=tmp_path, episodes=2, workers=1, quiet=True, resume=True)
    assert (tmp_path / "summary.json").read_bytes() == before


def test_score__names_the_first_failure_of_each_layout(tmp_path, capsys):
    """Failed episodes are counted in the table; the first one's reason is printed too."""
    policy = tmp_path / "sub" / "bad.py"
    policy.parent.mkdir()
    policy.write_text("def make(layout):\n    return Bad()\n\nclass Bad:\n    def act(self, obs):\n"
                      "        raise ValueError('no luck today')\n")  # fmt: skip
    score(f"{policy}:make", "cross", episodes=2, workers=1, record=False)
    err = capsys.readouterr().err
    assert "cross: 2 of 2 episodes failed; map" in err and "ValueError: no luck today" in err
