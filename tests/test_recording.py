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

import benchmark.recording.inspect as inspect_module
from benchmark.cli.recordings import main as cli_main
from benchmark.constants import SUBGOAL_NONE, SUBGOAL_RECALL
from benchmark.envs.env import RecallGridEnv
from benchmark.envs.render import AGENT_RGB, TYPE_COLORS
from benchmark.experts import GreedyExpert
from benchmark.maps.generator import generate_map
from benchmark.maps.layouts import load_layout
from benchmark.recording import (
    EPOCH_NS,
    STATS_FIELDS,
    STEP_NS,
    RunRecorder,
    board_frames,
    decoder_factories,
    events,
    foxglove_layout,
    iter_board_frames,
    read_mcap,
)
from benchmark.recording.episode import EpisodeLog
from benchmark.recording.inspect import draw_png, has_display, replay
from benchmark.recording.schema import (
    TOPIC_GRID,
    TOPIC_LOG,
    TOPIC_STATS,
    TOPIC_STEP,
    agent_cells,
    array_json,
    event_text,
    items_present,
    known_from,
    observations_json,
    text_mask,
    value_label,
)
from benchmark.scoring import rescore
from benchmark.scoring.metrics import summarize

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
    assert "recallgrid.StepStats:message" in printed  # typed (a struct of numbers), not raw bytes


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
    monkeypatch.setattr(inspect_module, "run_viewer", lambda argv: calls.append(argv) or 0)
    assert cli_main("view", [str(run / "run.mcap")]) == 0
    assert calls and calls[0][-1].endswith("run.rrd")


@pytest.mark.parametrize("flags", [[], ["--web"], ["--native"], ["--web", "--web-port", "0"]])
def test_view__binds_localhost_only(run, monkeypatch, flags):
    calls = []
    monkeypatch.setattr(inspect_module, "run_viewer", lambda argv: calls.append(argv) or 0)
    assert cli_main("view", [str(run / "run.rrd"), *flags]) == 0
    (argv,) = calls
    assert argv[argv.index("--bind") + 1] == "127.0.0.1" and "0.0.0.0" not in argv
    assert ("--serve-web" in argv) == ("--web" in flags or (not flags and not has_display()))
    if "--web-port" in flags:
        assert argv[argv.index("--web-viewer-port") + 1] == "0"


def mcap_messages(path):
    """(topic, log_time, publish_time, decoded message) of every message, in file order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=decoder_factories())
        return [
            (ch.topic, m.log_time, m.publish_time, msg)
            for _, ch, m, msg in reader.iter_decoded_messages(log_time_order=False)
        ]


def test_mcap__real_log_times_episode_after_episode(run, episodes, tmp_path):
    msgs = mcap_messages(run / "run.mcap")
    assert all(t >= EPOCH_NS and p == t for _, t, p, _ in msgs)
    spans: dict[int, list[int]] = {}
    for topic, t, _, msg in msgs:
        if topic in (TOPIC_GRID, TOPIC_LOG):  # foxglove protobuf: the stamp is the log time
            assert msg.timestamp.seconds * 10**9 + msg.timestamp.nanos == t
        k = (
            msg.episode
            if topic == TOPIC_STATS
            else msg.get("episode")
            if isinstance(msg, dict)
            else None
        )
        if k is not None:
            spans.setdefault(k, []).append(t)
    starts = [min(spans[k]) for k in range(len(episodes))]
    ends = [max(spans[k]) for k in range(len(episodes))]
    assert starts[0] == EPOCH_NS
    assert all(e < s for e, s in zip(ends, starts[1:], strict=False))  # no episode overlaps
    for k, ep in enumerate(episodes):
        assert ends[k] - starts[k] == len(ep.actions) * STEP_NS
    # deterministic: the same episodes give the same bytes
    with RunRecorder(tmp_path, "run", RUN_META, layout=LAYOUT, rrd=False) as rec:
        for ep in episodes:
            rec.add_episode(ep)
    assert (tmp_path / "run.mcap").read_bytes() == (run / "run.mcap").read_bytes()


def test_mcap__stats_are_protobuf_numbers(run, episodes):
    stats = [m for topic, _, _, m in mcap_messages(run / "run.mcap") if topic == TOPIC_STATS]
    assert len(stats) == sum(len(e.actions) + 1 for e in episodes)
    by_episode: dict[int, list] = {}
    for m in stats:
        by_episode.setdefault(m.episode, []).append(m)
    for k, ep in enumerate(episodes):
        rows = by_episode[k]
        assert [m.step for m in rows] == list(range(len(ep.actions) + 1))
        assert [m.inventory for m in rows[1:]] == ep.inventory and rows[0].inventory == 0
        assert [m.reward for m in rows[1:]] == ep.rewards
        assert rows[-1].recalls == ep.record()["recalls"] == ep.actions.count(4)
        assert rows[-1].known_types == sum(ep.revealed)
        assert getattr(rows[-1], "return") == pytest.approx(ep.record()["return"])
        assert [m.position for m in rows] == agent_cells(ep).tolist()
        assert [m.action for m in rows] == [-1, *ep.actions]


def test_foxglove_layout__ships_and_names_our_topics(run):
    path = foxglove_layout()
    doc = json.loads(path.read_text())
    assert path.parent.name == "recording" and doc["layout"]
    topics = {topic for topic, *_ in mcap_messages(run / "run.mcap")}
    text = json.dumps(doc["configById"])
    named = {t for t in topics if t in text}
    assert {TOPIC_GRID, TOPIC_LOG, TOPIC_STATS} <= named
    for panel in doc["configById"].values():
        for p in panel.get("paths", []):
            topic, field = p["value"].split(".", 1)
            assert topic == TOPIC_STATS and field in dict((f, 0) for f, *_ in STATS_FIELDS)


def test_recorder__mcap_only(tmp_path, episodes):
    with RunRecorder(tmp_path, "m", {}, rrd=False, layout=LAYOUT) as rec:
        rec.add_episode(episodes[0])
    assert [p.name for p in tmp_path.iterdir()] == ["m.mcap"]
    assert shutil.which(RERUN) or os.path.exists(RERUN)


def rrd_rows(path):
    """(entity, component) -> sorted (step, value) of every row of an .rrd's recording store."""
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.startswith("/__properties"):  # start time: differs run to run
            continue
        batch = chunk.to_record_batch()
        steps = batch.column("step").to_pylist() if "step" in batch.schema.names else None
        for f, col in zip(batch.schema, batch.columns, strict=True):
            if (f.metadata or {}).get(b"rerun:kind") == b"data":
                rows = zip(steps or [None] * len(col), col.to_pylist(), strict=True)
                out.setdefault((chunk.entity_path, f.name), []).extend(rows)
    return {
        k: sorted(v, key=lambda r: (-1 if r[0] is None else r[0], repr(r[1])))
        for k, v in out.items()
    }


def test_rrd__holds_every_view_of_every_episode(run, episodes):
    rows = rrd_rows(run / "run.rrd")
    cols = LAYOUT.board.cols
    for k, ep in enumerate(episodes):
        root, n = f"/episode/{k}", len(ep.actions)
        ((step, (seg,)),) = rows[(f"{root}/board", "SegmentationImage:buffer")]
        assert step == 0 and len(seg) == LAYOUT.board.num_cells
        assert seg[ep.start_cell] == 2 and {seg[i] for i in np.flatnonzero(LAYOUT.board.walls)} == {
            1
        }
        agent = rows[(f"{root}/agent", "Points2D:positions")]
        cells = agent_cells(ep)
        assert agent == [
            (t, [[cells[t] % cols + 0.5, cells[t] // cols + 0.5]]) for t in range(n + 1)
        ]
        trail = dict(rows[(f"{root}/trail", "LineStrips2D:strips")])
        assert sorted(trail) == list(range(n + 1))
        assert sum(len(s) for s in trail[n]) == n + 1  # the whole path, broken at recalls
        assert len(trail[n]) == 1 + ep.actions.count(4)
        items = dict(rows[(f"{root}/items", "Points2D:positions")])
        present = items_present(ep)
        assert all(len(items[t]) == present[t].sum() for t in items) and 0 in items
        inventory = rows[(f"{root}/scalars/inventory", "Scalars:scalars")]
        assert inventory == [(t + 1, [v]) for t, v in enumerate(ep.inventory)]
        assert [v for _, (v,) in rows[(f"{root}/scalars/reward", "Scalars:scalars")]] == ep.rewards
        assert len(rows[(f"{root}/scalars/subgoal", "Scalars:scalars")]) == n
        assert len(rows[(f"{root}/scalars/return", "Scalars:scalars")]) == n
        texts = [text for _, (text,) in rows.get((f"{root}/events", "TextLog:text"), [])]
        assert sorted(texts) == sorted(event_text(e) for e in events(ep))
        ((_, (doc,)),) = rows[(f"{root}/info", "TextDocument:text")]
        assert json.loads(doc.split("\n", 1)[1].rsplit("\n", 1)[0])["record"] == ep.record()
    from rerun.chunk import RrdReader

    assert RrdReader(run / "run.rrd").blueprints()  # and a blueprint that lays out the views
    assert (("/", "AnnotationContext:context")) in rows


def _observation_json(o):
    """The plain encoding: every array of the observation, one by one."""
    return "{" + ",".join(f'"{k}":{array_json(v)}' for k, v in o.items()) + "}"


def test_observations_json__equals_encoding_each_observation(episodes):
    for ep in episodes:
        assert observations_json(ep.observations) == [_observation_json(o) for o in ep.observations]
    f = np.array
    tricky = [
        {"x": f([0.0, 1.5]), "n": f([1], np.int8), "e": np.zeros((0, 2))},
        {"x": f([-0.0, 1.5]), "n": f([1], np.int8), "e": np.zeros((0, 2))},  # -0.0 is kept
        {"x": f([np.nan, np.inf]), "n": f([2], np.int8), "e": np.zeros((0, 2))},
        {"x": f([np.nan, np.inf]), "n": f([2], np.int8), "e": np.zeros((0, 2))},
        {"x": f([1.0, 2.0]), "n": f([2], np.int8), "e": np.zeros((0, 2))},
    ]
    texts = observations_json(tricky)
    assert texts == [_observation_json(o) for o in tricky]
    assert texts[1].startswith('{"x":[-0.0, 1.5]') and "NaN" in texts[2] and "Infinity" in texts[3]
    changing = [{"x": f([1, 2])}, {"x": f([1.0, 2.0])}, {"x": f([[1, 2]])}]  # dtype, shape
    assert observations_json(changing) == ['{"x":[1, 2]}', '{"x":[1.0, 2.0]}', '{"x":[[1, 2]]}']


def test_items_present__pickups_until_the_next_recall(episodes):
    for ep in episodes:
        present = np.ones(len(ep.item_cells), bool)
        expected = [present.copy()]
        for a, p in zip(ep.actions, ep.picked, strict=True):
            if a == 4:
                present[:] = True
            elif p >= 0:
                present[p] = False
            expected.append(present.copy())
        assert np.array_equal(items_present(ep), np.array(expected))


@pytest.mark.parametrize("cell", [1, 2, 4, 7, 16])
def test_board_frames__show_the_items_and_the_agent(episodes, cell):
    ep = episodes[5]
    frames = board_frames(LAYOUT, ep, cell)
    cols = LAYOUT.board.cols
    present = items_present(ep)
    for t, frame in enumerate(frames):
        r, c = divmod(int(agent_cells(ep)[t]), cols)
        square = frame[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
        assert (square == AGENT_RGB).all(axis=-1).any()  # the agent shows, however small
        assert (frame == AGENT_RGB).all(axis=-1).sum() == (square == AGENT_RGB).all(axis=-1).sum()
        if cell >= 4:
            for i in np.flatnonzero(present[t]):
                r, c = divmod(int(ep.item_cells[i]), cols)
                square = frame[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
                assert (square == TYPE_COLORS[ep.item_types[i]]).all(axis=-1).any()
    buffer = np.zeros((len(frames) + 3, *frames.shape[1:]), np.uint8)
    assert np.array_equal(board_frames(LAYOUT, ep, cell, buffer), frames)
    incremental = np.stack([f.copy() for f in iter_board_frames(LAYOUT, ep, cell)])
    assert np.array_equal(incremental, frames)


def test_board_frames__write_known_values(episodes):
    ep = next(e for e in episodes if any(e.revealed))
    frames = board_frames(LAYOUT, ep)
    assert frames.shape[1:] == (LAYOUT.board.rows * 16, LAYOUT.board.cols * 16, 3)
    blank = board_frames(LAYOUT, ep, values=False)
    known = known_from(ep, len(TYPE_COLORS))
    present = items_present(ep)
    cols = LAYOUT.board.cols
    for i, (flat, t) in enumerate(zip(ep.item_cells, ep.item_types, strict=True)):
        r, c = divmod(int(flat), cols)
        for k in (0, known[t] - 1, known[t], len(frames) - 1):
            if not 0 <= k < len(frames) or not present[k, i]:
                continue
            sq = frames[k, r * 16 : (r + 1) * 16, c * 16 : (c + 1) * 16]
            text = (sq != blank[k, r * 16 : (r + 1) * 16, c * 16 : (c + 1) * 16]).any(axis=-1)
            assert text.any() == (k >= known[t]), (i, k)
            if k >= known[t]:  # the glyphs of the value, and nothing else
                mask = text_mask(value_label(ep.hidden_values[t]))
                assert text.sum() == mask.sum()


def test_value_label__short_enough_for_a_cell():
    assert value_label(3.14453125) == "3.1" and value_label(-0.04) == "0.0"
    assert value_label(28.87) == "29" and value_label(-123.4) == "-123"
    assert text_mask("-123").shape == (5, 15) and text_mask("3.1").shape == (5, 9)


def test_recorder__abort_and_errors_keep_the_part_names(tmp_path, episodes):
    with (
        pytest.raises(RuntimeError, match="stop"),
        RunRecorder(tmp_path, "x", RUN_META, layout=LAYOUT) as rec,
    ):
        rec.add_episode(episodes[0])
        raise RuntimeError("stop")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap.part", "x.rrd.part"]
    meta, back, truncated = read_mcap(tmp_path / "x.mcap.part")
    assert meta == RUN_META and not truncated and len(back) == 1  # finished, under .part
    assert_same(episodes[0], back[0])
    v = subprocess.run([RERUN, "rrd", "verify", str(tmp_path / "x.rrd.part")], capture_output=True)
    assert v.returncode == 0, v.stderr
