"""Recordings: MCAP and RRD written as episodes end, read back exactly, inspected, re-scored."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from benchmark.constants import SUBGOAL_NONE, SUBGOAL_RECALL
from benchmark.env import RecallGridEnv
from benchmark.episode import EpisodeLog
from benchmark.experts import GreedyExpert
from benchmark.generator import generate_map
from benchmark.inspect import cli_main, draw_png, replay
from benchmark.layouts import load_layout
from benchmark.metrics import summarize
from benchmark.recording import (
    TOPIC_GRID,
    TOPIC_LOG,
    TOPIC_STEP,
    RunRecorder,
    decoder_factories,
    read_mcap,
    rescore,
)

RERUN = str(Path(sys.executable).with_name("rerun"))
LAYOUT = load_layout("maze")
RUN_META = {"policy": "mixed", "layout": "maze", "evalset": "test-v0", "evalset_sha256": "0" * 64}


class RandomRecaller:
    """Random moves, a recall now and then; reports random subgoals."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.goal = SUBGOAL_NONE

    def reset(self, obs: dict, info: dict) -> None:
        self.goal = SUBGOAL_NONE

    def act(self, obs: dict) -> int:
        a = 4 if self.rng.random() < 0.08 else int(self.rng.integers(4))
        if self.rng.random() < 0.2:
            self.goal = int(self.rng.integers(-2, 4))
        if a == 4:
            self.goal = SUBGOAL_RECALL
        return a

    def subgoal(self) -> int:
        return self.goal


def play(policy, seed: int, index: int, max_steps: int | None = None) -> EpisodeLog:
    """One episode logged as the scorer logs it (observations: one more than actions)."""
    env = RecallGridEnv(LAYOUT)
    m = generate_map(LAYOUT, seed)
    obs, info = env.reset(options={"map": m})
    log = EpisodeLog(
        meta={"layout": "maze", "map_index": index, "map_seed": m.seed, "policy": "p"},
        start_cell=m.start_cell,
        item_cells=m.item_cells.tolist(),
        item_types=m.item_types.tolist(),
        hidden_values=m.values.tolist(),
        optimal_length=17 + index,
    )
    policy.reset(obs, info)
    while True:
        if max_steps is not None and len(log.actions) >= max_steps:
            log.status, log.message = "timeout", "episode time limit"
            break
        a = policy.act(obs)
        log.observations.append(obs)
        obs, r, term, trunc, info = env.step(a)
        log.add_step(a, r, int(policy.subgoal()), info, int(env.state.pos[0]))
        if term or trunc:
            log.success = bool(term)
            break
    log.observations.append(obs)
    return log


@pytest.fixture(scope="module")
def episodes() -> list[EpisodeLog]:
    eps = [play(GreedyExpert(LAYOUT), s, i) for i, s in enumerate(range(4))]
    eps += [play(RandomRecaller(s), 100 + s, 4 + s) for s in range(3)]
    eps.append(play(RandomRecaller(9), 200, 7, max_steps=5))  # a timeout
    assert any(4 in e.actions for e in eps) and any(e.success for e in eps)
    return eps


@pytest.fixture(scope="module")
def run(tmp_path_factory, episodes) -> Path:
    out = tmp_path_factory.mktemp("rec")
    with RunRecorder(out, "run", RUN_META, layout=LAYOUT) as rec:
        for ep in episodes:
            rec.add_episode(ep)
    return out


def assert_same(a: EpisodeLog, b: EpisodeLog) -> None:
    for f in a.__dataclass_fields__:
        if f == "observations":
            continue
        assert getattr(a, f) == getattr(b, f), f
    assert len(a.observations) == len(b.observations)
    for oa, ob in zip(a.observations, b.observations, strict=True):
        assert oa.keys() == ob.keys()
        for k in oa:
            assert oa[k].dtype == ob[k].dtype and oa[k].shape == ob[k].shape, k
            assert np.array_equal(oa[k], ob[k]), k


def test_recorder__publishes_final_names(run):
    assert sorted(p.name for p in run.iterdir()) == ["run.mcap", "run.rrd"]


def test_read_mcap__round_trips_every_field(run, episodes):
    meta, back, truncated = read_mcap(run / "run.mcap")
    assert meta == RUN_META and not truncated
    assert len(back) == len(episodes)
    for a, b in zip(episodes, back, strict=True):
        assert_same(a, b)
        assert a.record() == b.record()


def test_rescore__equals_live_summary(run, episodes):
    live = summarize([e.record() for e in episodes])
    assert json.dumps(rescore(run / "run.mcap")) == json.dumps(live)


def test_mcap__decodes_with_shipped_factories(run, episodes):
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    with open(run / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=decoder_factories())
        for _, channel, _, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == TOPIC_STEP:
                assert set(msg) >= {"action", "reward", "subgoal", "observation", "inventory"}
            elif channel.topic == TOPIC_GRID:
                assert msg.encoding == "rgb8" and len(msg.data) == msg.height * msg.step
    steps = sum(len(e.actions) for e in episodes)
    assert counts[TOPIC_STEP] == steps
    assert counts[TOPIC_GRID] == steps + len(episodes)
    assert counts[TOPIC_LOG] >= 2 * len(episodes)


def test_rerun_cli__verifies_rrd_and_checks_mcap(run, tmp_path):
    help_text = subprocess.run([RERUN, "--help"], capture_output=True, text=True).stdout
    if "rrd" not in help_text or "mcap" not in help_text:
        pytest.skip("this rerun binary has no rrd/mcap subcommands")
    v = subprocess.run([RERUN, "rrd", "verify", str(run / "run.rrd")], capture_output=True)
    assert v.returncode == 0, v.stderr
    c = subprocess.run([RERUN, "mcap", "check", str(run / "run.mcap")], capture_output=True)
    assert c.returncode == 0, c.stderr
    out = tmp_path / "converted.rrd"
    subprocess.run([RERUN, "mcap", "convert", str(run / "run.mcap"), "-o", str(out)], check=True)
    printed = subprocess.run(
        [RERUN, "rrd", "print", "-v", str(out)], capture_output=True, text=True
    ).stdout
    assert "Image" in printed and "TextLog" in printed


def test_read_mcap__truncated_file_gives_a_prefix(run, episodes, tmp_path):
    data = (run / "run.mcap").read_bytes()
    rng = np.random.default_rng(0)
    cut = tmp_path / "cut.mcap"
    offsets = [0, 1, 8, 20, len(data) - 1, *rng.integers(0, len(data), 40).tolist()]
    counts = []
    for n in offsets:
        cut.write_bytes(data[:n])
        meta, back, truncated = read_mcap(cut)
        assert truncated
        assert [e.record() for e in back] == [e.record() for e in episodes[: len(back)]]
        counts.append(len(back))
    assert max(counts) >= len(episodes) - 1 and min(counts) == 0


def test_recorder__killed_run_part_file_is_readable(tmp_path):
    script = textwrap.dedent(
        f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_recording import LAYOUT, RUN_META, GreedyExpert, RunRecorder, play
        rec = RunRecorder({str(tmp_path)!r}, "killed", RUN_META, layout=LAYOUT)
        for i in range(3):
            rec.add_episode(play(GreedyExpert(LAYOUT), i, i))
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    p = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).parent.parent)
    assert p.returncode == -9
    part = tmp_path / "killed.mcap.part"
    assert part.exists() and not (tmp_path / "killed.mcap").exists()
    meta, back, truncated = read_mcap(part)
    assert truncated and meta == RUN_META
    expected = [play(GreedyExpert(LAYOUT), i, i) for i in range(3)]
    for a, b in zip(expected, back, strict=True):
        assert_same(a, b)
    assert rescore(part) == summarize([e.record() for e in expected])


def test_inspect__table_and_rrd_reads_sibling_mcap(run, capsys):
    assert cli_main("inspect", [str(run / "run.rrd")]) == 0
    out = capsys.readouterr().out
    assert "success" in out and "recalls" in out


def test_replay__prints_the_grid(run, episodes):
    buf = io.StringIO()
    frames = replay(LAYOUT, episodes[0], delay=0, out=buf)
    assert frames == len(episodes[0].actions) + 1
    text = buf.getvalue()
    for row in LAYOUT.grid:  # the walls of every row are drawn
        assert "".join(ch if ch == "#" else "." for ch in row) in text.replace("@", ".").translate(
            str.maketrans("abchgS", "......")
        )
    assert cli_main("inspect", [str(run / "run.mcap"), "--episode", "5", "--delay", "0"]) == 0


def test_png__writes_a_valid_png(run, episodes, tmp_path):
    png = tmp_path / "traj.png"
    assert cli_main("inspect", [str(run / "run.mcap"), "--png", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    other = draw_png(LAYOUT, episodes[5], tmp_path / "recall.png")
    assert other.stat().st_size > 1000


def test_rescore_cli__prints_json(run, episodes, capsys):
    assert cli_main("rescore", [str(run / "run.mcap")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["episodes"] == len(episodes)


def test_view__runs_rerun_on_the_rrd(run, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda argv: calls.append(argv) or 0)
    assert cli_main("view", [str(run / "run.mcap")]) == 0
    assert calls and calls[0][-1].endswith("run.rrd")


def test_recorder__mcap_only(tmp_path, episodes):
    with RunRecorder(tmp_path, "m", {}, rrd=False, layout=LAYOUT) as rec:
        rec.add_episode(episodes[0])
    assert [p.name for p in tmp_path.iterdir()] == ["m.mcap"]
    assert shutil.which(RERUN) or os.path.exists(RERUN)
