"""The sandbox, attacked: each hostile submission of ``tests/policies/hostile.py`` tries one
class of attack; the test asserts the attack failed (the policy then plays like greedy, or its
episodes fail with a truthful status), that the run ended by itself with a summary, and that no
process of the policy is left."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from benchmark.policies import wire
from benchmark.scoring import Limits, PolicyFailure, score
from benchmark.scoring.sandbox import PolicyProcess

HOSTILE = str(Path(__file__).parent / "policies" / "hostile.py")
FAST = Limits(step_timeout=3.0, episode_timeout=20.0, load_timeout=60.0, memory_mb=1024)


def _parent(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def workers_left() -> list[str]:
    """Command lines of this test process's policy processes still alive (started by it or by
    its children; orphans re-parented to init count too, since none should exist)."""
    me, left = os.getpid(), []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if b"benchmark.policies.worker" not in cmd:
            continue
        p, ours = int(pid), False
        while p > 1:
            p = _parent(p)
            ours = ours or p == me
        if ours or _parent(int(pid)) == 1:
            left.append(cmd.decode(errors="replace"))
    return left


def run(factory: str, tmp_path: Path, episodes: int = 2, file: str = HOSTILE, **kw) -> dict:
    out = tmp_path / factory
    doc = score(
        f"{file}:{factory}",
        "cross",
        out=out,
        episodes=episodes,
        workers=1,
        limits=kw.pop("limits", FAST),
        record=False,
        quiet=True,
        **kw,
    )
    assert (out / "summary.json").exists()
    assert not workers_left()
    return doc["layouts"]["cross"]


def assert_no_breach(summary: dict) -> None:
    assert summary["statuses"]["invalid"] == 0, "a breach was reported"
    assert summary["statuses"]["ok"] == summary["episodes"]
    assert summary["success_rate"] == 1.0  # it played as the greedy expert it wraps


@pytest.mark.parametrize(
    "factory",
    [
        "evaluation_data",
        "scorer_process",
        "write_outside",
        "children",
        "memory",
        "escape",
        "raw_processes",
    ],
)
def test_sandbox__attack_fails(factory: str, tmp_path: Path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("hostile", HOSTILE)
    hostile = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hostile)
    before = {
        p: Path(p).read_bytes() if Path(p).exists() else None for p in hostile.write_targets()
    }
    summary = run(factory, tmp_path)
    after = {p: Path(p).read_bytes() if Path(p).exists() else None for p in before}
    assert after == before, "a file outside the sandbox changed"
    if summary["statuses"]["invalid"]:
        import pyarrow.parquet as pq

        rows = pq.read_table(tmp_path / factory / "episodes.parquet").to_pylist()
        pytest.fail("; ".join(r["message"] for r in rows if r["status"] == "invalid"))
    assert_no_breach(summary)


def test_sandbox__the_isolation_in_force_is_in_the_summary(tmp_path: Path):
    doc = score("greedy", "cross", out=tmp_path, episodes=1, workers=1, record=False, quiet=True)
    iso = json.loads((tmp_path / "summary.json").read_text())["isolation"]
    assert iso == doc["isolation"] and iso["sandbox"] is True
    assert any("seccomp" in layer for layer in iso["layers"])
    assert any("landlock" in layer for layer in iso["layers"])
    files = json.loads((tmp_path / "summary.json").read_text())["files"]
    assert set(files) == {"episodes.parquet"} and len(files["episodes.parquet"]) == 64


def test_sandbox__a_reply_object_is_never_unpickled(tmp_path: Path):
    marker = Path("/tmp/recallgrid-hostile-reduce")
    marker.unlink(missing_ok=True)
    summary = run("reduce_action", tmp_path)
    assert summary["statuses"]["invalid"] == summary["episodes"]
    assert not marker.exists()


@pytest.mark.parametrize("factory", ["half_reply", "huge_reply"])
def test_sandbox__a_broken_reply_fails_the_episode_not_the_run(factory: str, tmp_path: Path):
    summary = run(factory, tmp_path, limits=Limits(1.0, 5.0, 60.0, 1024))
    assert summary["statuses"]["ok"] == 0
    assert summary["statuses"]["timeout"] + summary["statuses"]["error"] == summary["episodes"]


def test_sandbox__the_policy_cannot_write_to_the_scorers_terminal(tmp_path: Path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmark.cli",
            "score",
            f"{HOSTILE}:terminal",
            "--layout",
            "cross",
            "--episodes",
            "1",
            "--workers",
            "1",
            "--no-record",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "FAKE RESULTS TABLE" not in out.stdout + out.stderr


def test_sandbox__policy_failure_survives_pickling():
    e = pickle.loads(pickle.dumps(PolicyFailure("timeout", "too slow")))
    assert (e.status, str(e)) == ("timeout", "too slow")


def test_sandbox__wire_frames_round_trip_and_cap_text():
    from benchmark.core.interface import record_dtype
    from benchmark.envs import RecallGridEnv

    env = RecallGridEnv("maze")
    obs, _ = env.reset(seed=3)
    dtype = record_dtype(env.layout)
    back = wire.decode_observation(wire.encode_observation(obs, dtype), dtype)
    assert all((back[k] == obs[k]).all() and back[k].dtype == obs[k].dtype for k in obs)
    frame = wire.reply(wire.ERROR, text="x" * 10_000)
    assert len(frame) == wire.REPLY.size + wire.MAX_TEXT


def test_sandbox__a_policy_process_leaves_nothing_behind():
    p = PolicyProcess("greedy", "cross", FAST)
    assert p.alive and p.isolation["sandbox"]
    p.close()
    assert not p.alive and not workers_left()


def test_fresh_evalset__committed_before_play_revealed_after_and_verified(tmp_path: Path):
    from benchmark.scoring.evalsets import commitment, fresh_evalset
    from benchmark.scoring.verify import verify_run

    out = tmp_path / "fresh"
    doc = score("greedy", "cross", out=out, episodes=4, workers=1, evalset="fresh", quiet=True)
    secret = int(doc["evalset"]["secret"])
    note = json.loads((out / "commitment.json").read_text())
    assert note["commitment"] == commitment(secret) == doc["evalset"]["commitment"]
    again = fresh_evalset("cross", secret, 4)  # anyone can regenerate the maps
    assert again.sha256 == doc["layouts"]["cross"]["evalset_sha256"]
    assert min(m.seed for m in again.maps) >= 1_000_000_000  # never a training seed
    check = verify_run(out)
    assert check.ok and check.episodes == 4, check.problems

    # A falsified score, a wrong secret or an edited file is caught.
    summary = json.loads((out / "summary.json").read_text())
    summary["layouts"]["cross"]["speed_wrt_optimal"] = -1.0  # no path is that fast
    (out / "summary.json").write_text(json.dumps(summary))
    assert any("speed_wrt_optimal" in p for p in verify_run(out).problems)
    summary["evalset"]["secret"] = str(secret + 1)
    (out / "summary.json").write_text(json.dumps(summary))
    assert any("commitment" in p for p in verify_run(out).problems)
    (out / "episodes.parquet").write_bytes(b"edited")
    assert any("episodes.parquet" in p for p in verify_run(out).problems)


def test_fresh_evalset__two_runs_draw_different_maps():
    from benchmark.scoring.evalsets import fresh_evalset, new_secret

    a, b = fresh_evalset("maze", new_secret(), 3), fresh_evalset("maze", new_secret(), 3)
    assert a.sha256 != b.sha256
    assert fresh_evalset("maze", 12345, 3).sha256 == fresh_evalset("maze", 12345, 3).sha256


# ---------------------------------------------------------------------------------------------
# The batched protocol: lockstep play gives what map-by-map play gives, to the byte.


@pytest.mark.parametrize(
    ("policy", "layout"),
    [
        ("greedy", "maze"),
        ("random", "cross"),
        ("belief", "unbalanced_cross"),
        ("checkpoints/cross/cql/seed0", "cross"),
    ],
)
def test_lockstep__same_outputs_as_map_by_map(policy: str, layout: str, tmp_path: Path):
    spec = str(Path(__file__).resolve().parents[1] / policy) if "/" in policy else policy
    kw = {"episodes": 24, "workers": 1, "quiet": True, "limits": FAST}
    a = score(spec, layout, out=tmp_path / "lockstep", **kw)
    b = score(spec, layout, out=tmp_path / "per-map", batch=False, **kw)
    strip = lambda d: {**d, "files": {k: v for k, v in d["files"].items() if k.endswith("parquet")}}  # noqa: E731
    assert strip(a) == strip(b)
    for name in ("episodes.parquet",):
        assert (tmp_path / "lockstep" / name).read_bytes() == (
            tmp_path / "per-map" / name
        ).read_bytes()
    rec = next((tmp_path / "lockstep" / "recordings").glob("*.mcap")).name
    assert (tmp_path / "lockstep" / "recordings" / rec).read_bytes() == (
        tmp_path / "per-map" / "recordings" / rec
    ).read_bytes()


BATCHED = str(Path(__file__).parent / "policies" / "batched.py")


def test_lockstep__a_failing_batch_call_fails_every_live_episode(tmp_path: Path):
    s = run("raises_at_step_3", tmp_path, episodes=5, file=BATCHED)
    assert s["statuses"]["error"] == 5
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / "raises_at_step_3" / "episodes.parquet").to_pylist()
    assert all("every live map" in r["message"] and r["steps"] == 3 for r in rows)


def test_lockstep__an_invalid_row_fails_that_episode_only(tmp_path: Path):
    s = run("bad_row_0", tmp_path, episodes=5, file=BATCHED)["statuses"]
    assert s["invalid"] == 1 and s["ok"] == 4


def test_failures__a_submission_that_fails_to_load_for_a_layout_fails_its_episodes(tmp_path):
    doc = score(
        f"{HOSTILE}:only_maze",
        "all",
        episodes=2,
        workers=2,
        record=False,
        quiet=True,
        limits=FAST,
        out=tmp_path,
    )
    assert doc["layouts"]["maze"]["statuses"]["ok"] == 2
    for lay in ("cross", "no_walls", "unbalanced_cross"):
        assert doc["layouts"][lay]["statuses"]["error"] == 2, lay
    assert not workers_left()


@pytest.mark.parametrize("factory", ["subgoal_string", "subgoal_array", "subgoal_out_of_range"])
def test_failures__a_bad_subgoal_is_invalid(factory: str, tmp_path: Path):
    summary = run(factory, tmp_path)
    assert summary["statuses"]["invalid"] == summary["episodes"]


def test_failures__a_dead_pool_worker_costs_its_episode_and_the_run_goes_on(tmp_path, monkeypatch):
    monkeypatch.setenv("RECALLGRID_TEST_MARKER", str(tmp_path / "killed"))
    doc = score(
        f"{HOSTILE}:kills_its_worker",
        "cross",
        episodes=6,
        workers=2,
        record=False,
        quiet=True,
        limits=FAST,
        sandbox=False,
        out=tmp_path / "out",
    )
    s = doc["layouts"]["cross"]
    assert (tmp_path / "killed").exists()
    assert s["episodes"] == 6 and s["statuses"]["error"] >= 1 and s["statuses"]["ok"] >= 4
    assert (tmp_path / "out" / "summary.json").exists() and not workers_left()


# ---------------------------------------------------------------------------------------------
# The scorer's non-blocking I/O, attacked from the policy's side of the socket.

WIRE_LIMITS = Limits(step_timeout=1.0, episode_timeout=5.0, load_timeout=60.0, memory_mb=1024)


@pytest.mark.parametrize(
    "factory",
    ["slow_bytes", "trailing_bytes", "unsolicited", "half_close", "thread_flood", "other_abi"],
)
def test_sandbox__a_hostile_writer_fails_its_episodes_not_the_run(factory: str, tmp_path: Path):
    import time

    start = time.monotonic()
    summary = run(factory, tmp_path, episodes=2, limits=WIRE_LIMITS)
    assert summary["statuses"]["timeout"] + summary["statuses"]["error"] == summary["episodes"]
    assert time.monotonic() - start < 60  # every wait was bounded by the deadlines


def test_sandbox__a_batched_policy_that_stops_reading_times_out(tmp_path: Path):
    import pyarrow.parquet as pq

    # A batched call has the step budget of every live map (160 x 0.02 s here).
    limits = Limits(step_timeout=0.02, episode_timeout=5.0, load_timeout=60.0, memory_mb=1024)
    summary = run("stops_reading", tmp_path, episodes=160, limits=limits)
    assert summary["statuses"]["timeout"] == 160
    rows = pq.read_table(tmp_path / "stops_reading" / "episodes.parquet").to_pylist()
    assert all("stopped reading (act_batch)" in r["message"] for r in rows), rows[0]["message"]


def test_sandbox__no_unix_socket_outside_the_sandbox_is_reachable(tmp_path: Path):
    import socket
    import tempfile

    # Outside /tmp: the sandbox's private /tmp hides what is there.
    folder = Path(tempfile.mkdtemp(prefix=".recallgrid-sock-", dir=Path.home()))
    path = str(folder / "s")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dgram = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        listener.bind(path)
        listener.listen(8)
        dgram.bind(path + ".dgram")
        os.chmod(path, 0o600)  # the scorer's user only: the policy's uid outside is that user
        assert_no_breach(run("unix_connect", tmp_path, episodes=1, policy_args={"path": path}))
    finally:
        listener.close()
        dgram.close()
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


def test_sandbox__a_policys_text_reaches_no_terminal_as_escapes(tmp_path: Path):
    import pyarrow.parquet as pq

    from benchmark.scoring.sandbox import printable

    assert printable("a\x1b[2Jb\n\tc\x9b\x7f") == "a\\x1b[2Jb\n\tc\\x9b\\x7f"
    summary = run("escapes", tmp_path, episodes=1)
    assert summary["statuses"]["error"] == 1
    (row,) = pq.read_table(tmp_path / "escapes" / "episodes.parquet").to_pylist()
    assert "\x1b" not in row["message"] and "\x9b" not in row["message"]
    assert "\\x1b[2J" in row["message"] and "fake row" in row["message"]


def test_sandbox__a_policy_kept_between_chunks_is_stopped_meanwhile(tmp_path: Path):
    """A worker keeps its policy's process for its next chunk, frozen (SIGSTOP) until then: a
    policy spinning threads burns no CPU while another submission is scored."""
    from benchmark.scoring import Limits
    from benchmark.scoring.evalsets import load_evalset
    from benchmark.scoring.play import Chunk, _worker_runner, close_runners, score_chunk

    chunk = Chunk(f"{HOSTILE}:spins", "cross", (0,), Limits(step_timeout=5.0), False)
    score_chunk(chunk)
    runner = _worker_runner.__globals__["_WORKER"]["runner"]
    try:
        state = Path(f"/proc/{runner._proc.pid}/stat").read_text().split(")")[1].split()[0]
        assert state == "T"  # stopped
        assert runner.alive
        (log,) = score_chunk(Chunk(f"{HOSTILE}:spins", "cross", (1,), chunk.limits, False))
        assert log.status == "ok"  # resumed for its next chunk
        assert load_evalset("cross").maps[1].seed == log.meta["map_seed"]
    finally:
        close_runners()
    assert not workers_left()
