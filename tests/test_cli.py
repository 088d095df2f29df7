"""The ``recallgrid`` command as a user meets it: every user error is one line on stderr naming
what was wrong, exit code 2, no traceback; suggestions for typos; no silent overwrites."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from benchmark import __version__
from benchmark.cli.datasets import main as datasets_main
from benchmark.policies.submission import display_name
from benchmark.recording import RunRecorder
from benchmark.recording.episode import EpisodeLog

ROOT = Path(__file__).resolve().parent.parent
CHECKPOINT = "checkpoints/cross/cql/seed0"
GREEDY_DS = "recallgrid/maze/greedy-v0"


def recallgrid(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    """The real entry point in a subprocess (warnings off: the test is about our messages)."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "COLUMNS": "200"}
    return subprocess.run(
        [sys.executable, "-m", "benchmark.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def assert_user_error(p: subprocess.CompletedProcess, *words: str) -> None:
    both = p.stdout + p.stderr
    assert "Traceback" not in both, both
    assert p.returncode == 2, both
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("recallgrid"), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """A folder of wrong things to hand the command: not-recordings, a garbage .mcap, a broken
    layout, a broken score file, an .rrd without its .mcap, a real recording, a fake
    checkpoint folder."""
    from benchmark.envs.env import RecallGridEnv
    from benchmark.experts import GreedyExpert
    from benchmark.maps.generator import generate_map
    from benchmark.maps.layouts import load_layout

    d = tmp_path_factory.mktemp("files")
    (d / "summary.json").write_text("{}\n")
    (d / "garbage.mcap").write_bytes(b"not an mcap file\n")
    (d / "lonely.rrd").write_bytes(b"\0")
    (d / "bad_layout.txt").write_text("name: x\n\n#####\n#A?.#\n#####\n")
    (d / "scores").mkdir()
    (d / "scores" / "broken.json").write_text("{not json")
    (d / "folder").mkdir()
    ckpt = d / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text("{}\n")
    (ckpt / "model.safetensors").write_bytes(b"")
    layout = load_layout("maze")
    env, m = RecallGridEnv(layout), generate_map(layout, 0)
    obs, info = env.reset(options={"map": m})
    log = EpisodeLog(
        meta={"layout": "maze", "map_index": 0, "map_seed": m.seed, "policy": "greedy"},
        start_cell=m.start_cell,
        item_cells=m.item_cells.tolist(),
        item_types=m.item_types.tolist(),
        hidden_values=m.values.tolist(),
        optimal_length=20,
    )
    policy = GreedyExpert(layout)
    policy.reset(obs, info)
    while True:
        a = policy.act(obs)
        log.observations.append(obs)
        obs, r, term, trunc, info = env.step(a)
        log.add_step(a, r, int(policy.subgoal()), info, int(env.state.pos[0]))
        if term or trunc:
            log.success = bool(term)
            break
    log.observations.append(obs)
    meta = {"policy": "greedy", "layout": "maze", "evalset": "t-v0", "evalset_sha256": "0" * 64}
    with RunRecorder(d, "run", meta, layout=layout) as rec:
        rec.add_episode(log)
    return d


# (arguments, words the one-line message must hold); {f} is the `files` folder.
BAD_INPUT = [
    ([], ["COMMAND"]),
    (["scor", "greedy"], ["COMMAND", "did you mean 'score'"]),
    (["lyout", "maze"], ["did you mean 'layout'"]),
    # score
    (["score"], ["policy"]),
    (["score", "greedy", "--evalset", "fersh"], ["--evalset", "did you mean 'fresh'"]),
    (["verify"], ["out"]),
    (["score", "greedy", "--policy-arg", "nokey"], ["--policy-arg", "key=value"]),
    (["score", "greedy", "--name", "../x"], ["--name"]),
    (["verify", "/no/such/run"], ["/no/such/run"]),
    (["verify", "/"], ["summary.json"]),
    (["score", "greedy", "--layout", "maz"], ["--layout", "did you mean 'maze'"]),
    (["score", "greedy", "--layout", "crosss"], ["--layout", "did you mean 'cross'"]),
    (["score", "greedy", "--episodes", "0"], ["--episodes", "1-160"]),
    (["score", "greedy", "--episodes", "-3"], ["--episodes", "1-160"]),
    (["score", "greedy", "--episodes", "999"], ["--episodes", "1-160"]),
    (["score", "greedy", "--episodes", "many"], ["--episodes", "integer"]),
    (["score", "greedy", "--workers", "0"], ["--workers", "at least 1"]),
    (["score", "greedy", "--step-timeout", "0"], ["--step-timeout", "positive"]),
    (["score", "greedy", "--episode-timeout", "-1"], ["--episode-timeout", "positive"]),
    (["score", "greedy", "--memory-mb", "0"], ["--memory-mb", "at least 1"]),
    (["score", "greedy", "--layout", "cross", "--resume"], ["--resume", "--out"]),
    (["score", "greedy", "--out", "{f}/summary.json"], ["--out", "summary.json"]),
    (["score", "nosuch", "--episodes", "1", "--workers", "1", "--no-record"], ["nosuch"]),
    # play
    (["play", "nosuch"], ["nosuch"]),
    (["play", "{f}/nofile.py:make"], ["nofile.py"]),
    (["play", "--layout", "nowalls"], ["--layout", "did you mean 'no_walls'"]),
    (["play", "--seed", "-1"], ["--seed", "at least 0"]),
    (["play", "--episodes", "0"], ["--episodes"]),
    (["play", CHECKPOINT, "--layout", "maze"], ["cross", "maze"]),
    (["play", "{f}/ckpt"], ["ckpt"]),
    # leaderboard
    (["leaderboard", "--output", "{f}/missing/LEADERBOARD.md"], ["--output", "missing"]),
    (["leaderboard", "--output", "{f}/folder"], ["--output", "folder"]),
    (["leaderboard", "--scores", "{f}/missing"], ["--scores", "missing"]),
    (["leaderboard", "--scores", "{f}/folder"], ["--scores", "no score files"]),
    (["leaderboard", "--scores", "{f}/scores", "--output", "{f}/L.md"], ["broken.json"]),
    # evalsets
    (["evalsets", "verfy"], ["action", "did you mean 'verify'"]),
    (["evalsets", "--dir", "{f}/missing"], ["--dir", "missing"]),
    (["evalsets", "--dir", "{f}/summary.json"], ["--dir", "summary.json"]),
    (["evalsets", "--dir", "{f}/folder"], ["maze-v0.json", "no evaluation set"]),
    # layout
    (["layout"], ["layout"]),
    (["layout", "maz"], ["layout", "did you mean 'maze'"]),
    (["layout", "{f}/bad_layout.txt"], ["bad_layout.txt:"]),
    (["layout", "{f}/folder"], ["layout", "folder"]),
    (["layout", "{f}/garbage.mcap"], ["garbage.mcap"]),
    # datasets
    (["datasets"], ["ACTION"]),
    (["datasets", "lst"], ["ACTION", "did you mean 'list'"]),
    (["datasets", "build"], ["id"]),
    (["datasets", "build", "recallgrid/maze/greedy-v2"], ["id", "did you mean"]),
    (["datasets", "build", GREEDY_DS, "--episodes", "0"], ["--episodes", "at least 1"]),
    (["datasets", "build", GREEDY_DS, "--workers", "0"], ["--workers", "at least 1"]),
    (["datasets", "download", "recallgrid/maze/greedy"], ["id", "did you mean"]),
    (["datasets", "download", GREEDY_DS, "--retries", "-1"], ["--retries", "at least 0"]),
    (["datasets", "verify", "recallgrid/mze/optimal-v0"], ["id", "did you mean"]),
    (["datasets", "export", GREEDY_DS], ["--format"]),
    (["datasets", "get", "recallgrid/moon/greedy-v0"], ["recallgrid/moon/greedy-v0"]),
    (["datasets", "publish", GREEDY_DS], ["--to"]),
    (["datasets", "export", GREEDY_DS, "--format", "mcp"], ["--format", "did you mean 'mcap'"]),
    (["datasets", "export", "all", "--format", "mcap"], ["id", "'all'"]),
    (
        ["datasets", "export", GREEDY_DS, "--format", "mcap", "--output", "{f}/no/x.mcap"],
        ["--output", "no"],
    ),
    (["datasets", "--cache", "{f}/empty", "export", GREEDY_DS, "--format", "mcap"], ["greedy-v0"]),
    # inspect, view, rescore
    (["inspect"], ["file"]),
    (["inspect", "{f}/missing.mcap"], ["file", "no such file"]),
    (["inspect", "{f}/summary.json"], ["file", "expected a recording"]),
    (["inspect", "{f}/folder"], ["file", "folder"]),
    (["inspect", "{f}/garbage.mcap"], ["file", "not a RecallGrid recording"]),
    (["inspect", "{f}/lonely.rrd"], ["file", "no .mcap"]),
    (["inspect", "{f}/run.mcap", "--episode", "99"], ["--episode", "99"]),
    (["inspect", "{f}/run.mcap", "--episode", "-1"], ["--episode", "at least 0"]),
    (["inspect", "{f}/run.mcap", "--delay", "-1"], ["--delay"]),
    (["inspect", "{f}/run.mcap", "--png", "{f}/missing/x.png"], ["--png", "missing"]),
    (["view", "{f}/summary.json"], ["file", "expected a recording"]),
    (["view", "{f}/garbage.mcap"], ["file", "not a RecallGrid recording"]),
    (["rescore", "{f}/missing.rrd"], ["file", "no such file"]),
    (["rescore", "{f}/summary.json"], ["file", "expected a recording"]),
    (["rescore", "{f}/garbage.mcap"], ["file", "not a RecallGrid recording"]),
    # train (the baselines extra)
    (["train", "nosuch"], ["method", "nosuch"]),
    (["train", "cql", "--layout", "maz"], ["layout", "maz"]),
    (["train", "cql", "--envs", "0"], ["envs"]),
    (["train", "cql", "--out", "{f}/folder", "--resume"], ["resume"]),
    (["train", "cql", "--out", "{f}/ckpt"], ["ckpt", "--force", "--out"]),
    (["train", "rl2", "--out", "{f}/ckpt"], ["ckpt", "--force", "--out"]),
]


@pytest.mark.parametrize(
    ("args", "words"), BAD_INPUT, ids=[" ".join(a) or "(nothing)" for a, _ in BAD_INPUT]
)
def test_cli__every_bad_input_is_one_line_exit_2(files, args, words):
    args = [a.format(f=files) for a in args]
    assert_user_error(recallgrid(*args), *words)


def test_cli__every_subcommand_is_walked():
    """The bad-input table covers every command of the parser and every datasets action."""
    from benchmark.cli import OWN_PARSERS, build_parser

    walked = {a[0] for a, _ in BAD_INPUT if a}
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) | set(OWN_PARSERS) <= walked
    actions = {a[1] for a, _ in BAD_INPUT if a[:1] == ["datasets"] and len(a) > 1}
    assert {"list", "build", "download", "verify", "export", "get", "publish"} - {"list"} <= actions


def test_cli__version():
    p = recallgrid("--version")
    assert p.returncode == 0 and p.stdout.strip() == f"recallgrid {__version__}"


def test_cli__every_flag_and_positional_has_help():
    from benchmark.cli import build_parser
    from benchmark.cli.datasets import _parser as datasets_parser
    from benchmark.cli.recordings import _parser as recordings_parser

    parsers = []
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    parsers += [p for p in sub.choices.values() if p.add_help]  # the ones parsing here
    parsers += [recordings_parser(c) for c in ("inspect", "view", "rescore")]
    ds = datasets_parser()
    parsers.append(ds)
    parsers += next(a for a in ds._actions if a.dest == "command").choices.values()
    for parser in parsers:
        for action in parser._actions:
            if action.dest not in ("help", "command"):
                assert action.help, (parser.prog, action.dest)


def test_cli__did_you_mean_suggests_the_closest_name():
    assert_user_error(recallgrid("evalset"), "did you mean 'evalsets'")
    assert_user_error(recallgrid("score", "greedy", "--layout", "unbalanced"), "unbalanced_cross")
    p = recallgrid("score", "greedy", "--layout", "zzzz")
    assert_user_error(p, "--layout", "expected one of")
    assert "did you mean" not in p.stderr


@pytest.mark.parametrize(
    ("spec", "name"),
    [
        ("greedy", "greedy"),
        ("pkg.module:make", "pkg.module.make"),
        ("tests/policies/agent.py:make", "agent"),
        (CHECKPOINT, "cql-cross-seed0"),
        (CHECKPOINT + "/", "cql-cross-seed0"),
        (str(ROOT / CHECKPOINT), "cql-cross-seed0"),
        (str(ROOT / CHECKPOINT) + "/", "cql-cross-seed0"),
        (CHECKPOINT + "/config.json", "cql-cross-seed0"),
        ("checkpoints/no_walls/cql-star-r/seed2", "cql-star-r-no_walls-seed2"),
        ("/tmp/my runs/agent v2/", "agent-v2"),
        ("./", ROOT.name),
    ],
)
def test_display_name__short_and_file_name_safe(spec, name, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert display_name(spec) == name
    assert "/" not in display_name(spec)


@pytest.mark.parametrize(
    ("form", "cwd"),
    [("absolute", "/"), ("relative", "root"), ("trailing slash", "root")],
)
def test_score__a_checkpoint_folder_with_recordings(form, cwd, tmp_path):
    spec = {
        "absolute": str(ROOT / CHECKPOINT),
        "relative": CHECKPOINT,
        "trailing slash": CHECKPOINT + "/",
    }[form]
    out = tmp_path / "out"
    p = recallgrid(
        "score", spec, "--layout", "cross", "--episodes", "2", "--workers", "1", "--out",
        str(out), cwd=Path(cwd) if cwd == "/" else ROOT,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    assert (out / "recordings" / "cql-cross-seed0-cross.mcap").is_file()
    assert (out / "summary.json").is_file()


def test_datasets_export__refuses_to_overwrite_without_force(tmp_path):
    cache = str(tmp_path / "cache")
    build = ["--cache", cache, "build", GREEDY_DS, "--episodes", "3", "--workers", "1"]
    assert datasets_main(build) == 0
    target = tmp_path / "x.mcap"
    export = ["--cache", cache, "export", GREEDY_DS, "--format", "mcap", "--output", str(target)]
    assert datasets_main(export) == 0
    first = target.read_bytes()
    target.write_bytes(b"mine")
    assert_user_error(recallgrid("datasets", *export), "x.mcap", "--force", "--output")
    assert target.read_bytes() == b"mine"
    assert datasets_main([*export, "--force"]) == 0
    assert target.read_bytes() == first


def test_train__refuses_a_finished_checkpoint_without_force(tmp_path):
    pytest.importorskip("torch")
    from baselines.methods import ConfigError, TrainConfig
    from baselines.train import Trainer

    cfg = dict(online_steps=4, envs=2, batch_size=4, hidden=8, eval_every=4, eval_maps=2,
               checkpoint_every=4, layout="cross", out=tmp_path / "run")  # fmt: skip
    folder = Trainer(TrainConfig("base", **cfg), progress=False).run()
    weights = (folder / "model.safetensors").read_bytes()
    with pytest.raises(ConfigError, match=r"finished checkpoint; pass --force .* another --out"):
        Trainer(TrainConfig("base", **cfg), progress=False).run()
    assert (folder / "model.safetensors").read_bytes() == weights
    Trainer(TrainConfig("base", **(cfg | {"seed": 1})), progress=False).run(force=True)
    assert (folder / "model.safetensors").read_bytes() != weights
