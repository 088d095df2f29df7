"""The paper's baselines: every method trains, checkpoints round-trip, resume is exact, configs
are validated, and a saved checkpoint is scored through the scorer's isolation."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from baselines import checkpoints
from baselines.methods import METHODS, ConfigError, TrainConfig
from baselines.rl2 import RL2Actor, RL2Config, RL2Trainer
from baselines.train import Trainer
from baselines.transitions import expert_transitions
from benchmark import datasets, score
from benchmark.core.observation import observe
from benchmark.core.rules import init_state, step
from benchmark.maps.layouts import load_layout
from benchmark.policies.architectures import CheckpointError, load_checkpoint
from benchmark.scoring.evalsets import load_evalset

EPISODES = 40


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """Small greedy and optimal datasets of two layouts in a private cache."""
    root = tmp_path_factory.mktemp("cache")
    for dataset_id in ("cross/greedy", "cross/optimal"):
        datasets.build(f"recallgrid/{dataset_id}-v0", episodes=EPISODES, cache_dir=root)
    return root


@pytest.fixture(autouse=True)
def _cache_env(cache, monkeypatch):
    monkeypatch.setenv(datasets.CACHE_ENV, str(cache))


def tiny(method: str, out: Path, layout: str = "cross", **kw) -> TrainConfig:
    base = dict(bc_steps=15, offline_steps=15, online_steps=30, envs=6, batch_size=32, hidden=32,
                eval_every=20, eval_maps=6, checkpoint_every=20, dataset_episodes=EPISODES,
                target_every=10)  # fmt: skip
    return TrainConfig(method, layout=layout, out=out, **(base | kw))


@pytest.mark.parametrize("method", list(METHODS))
def test_train__every_method_runs_and_saves_a_checkpoint(method, tmp_path):
    folder = Trainer(tiny(method, tmp_path), progress=False).run()
    config = json.loads((folder / "config.json").read_text())
    assert config["architecture"] == checkpoints.ARCHITECTURE
    assert config["training"]["complete"] is True
    assert config["training"]["steps_done"] == config["training"]["steps_total"]
    rows = (folder / "curves.csv").read_text().splitlines()
    assert rows[0].startswith("step,phase") and len(rows) >= 3
    assert (folder / "curves.png").stat().st_size > 0
    assert not (folder / checkpoints.RESUME_JSON).exists()


def test_train__same_seed_same_weights_other_seed_other_weights(tmp_path):
    a = Trainer(tiny("cql-r", tmp_path / "a"), progress=False).run()
    b = Trainer(tiny("cql-r", tmp_path / "b"), progress=False).run()
    c = Trainer(tiny("cql-r", tmp_path / "c", seed=1), progress=False).run()
    weights = [(f / "model.safetensors").read_bytes() for f in (a, b, c)]
    assert weights[0] == weights[1] != weights[2]


@pytest.mark.parametrize("method", ["cql", "rh-mr"])
def test_train__a_stopped_run_resumes_to_the_same_weights(method, tmp_path):
    whole = Trainer(tiny(method, tmp_path / "whole", her=True), progress=False).run()
    # Stop in the online phase, between checkpoints' worth of state, then resume.
    first = Trainer(tiny(method, tmp_path / "split", her=True), progress=False)
    first.run(stop_at=40)
    assert (tmp_path / "split" / checkpoints.RESUME_JSON).exists()
    cfg = json.loads((tmp_path / "split" / "config.json").read_text())
    assert cfg["training"]["complete"] is False
    with pytest.raises(ConfigError, match="--resume"):
        Trainer(tiny(method, tmp_path / "split", her=True), progress=False).run()
    with pytest.raises(ConfigError, match="online_steps"):
        Trainer(
            tiny(method, tmp_path / "split", her=True, online_steps=31, resume=True),
            progress=False,
        ).run()
    Trainer(tiny(method, tmp_path / "split", her=True, resume=True), progress=False).run()
    assert (whole / "model.safetensors").read_bytes() == (
        tmp_path / "split" / "model.safetensors"
    ).read_bytes()

    def curves(folder: Path) -> list[list[str]]:  # all but elapsed_s, which is wall time
        return [row.split(",")[:-1] for row in (folder / "curves.csv").read_text().splitlines()]

    assert curves(whole) == curves(tmp_path / "split")


def test_checkpoint__round_trip_gives_identical_actions(tmp_path):
    trainer = Trainer(tiny("ip", tmp_path, rnd=True), progress=False)
    folder = trainer.run()
    layout = load_layout("cross")
    policy = load_checkpoint(folder, layout)
    from baselines.agent import Controller

    live = Controller(layout, trainer.method, trainer.upper.net, trainer.lower.net, 30)
    live.begin(1)
    policy.reset({}, {})
    maps = load_evalset("cross").maps[:3]
    for m in maps:
        state = init_state(layout, [m])
        live.begin(1)
        policy.reset({}, {})
        while not state.done[0]:
            obs = observe(state)
            a_live, g_live, _ = live.act(obs)
            a = policy.act({k: v[0] for k, v in obs.items()})
            assert a == int(a_live[0]) and policy.subgoal() == int(g_live[0])
            step(state, np.array([a]))


def test_checkpoint__bad_files_are_refused_with_the_file_and_field(tmp_path):
    folder = Trainer(tiny("cql", tmp_path), progress=False).run()
    layout = load_layout("cross")
    with pytest.raises(CheckpointError, match="trained on layout 'cross'"):
        load_checkpoint(folder, load_layout("maze"))
    config = json.loads((folder / "config.json").read_text())
    (folder / "config.json").write_text(json.dumps(config | {"architecture": "resnet"}))
    with pytest.raises(CheckpointError, match=r"config\.json: field 'architecture'"):
        load_checkpoint(folder, layout)
    bad = config | {"train": config["train"] | {"hidden": "wide"}}
    (folder / "config.json").write_text(json.dumps(bad))
    with pytest.raises(CheckpointError, match="field 'hidden' must be int"):
        load_checkpoint(folder, layout)
    bigger = config | {"train": config["train"] | {"hidden": 64}}
    (folder / "config.json").write_text(json.dumps(bigger))
    with pytest.raises(CheckpointError, match="weights do not fit"):
        load_checkpoint(folder, layout)
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "model.safetensors").write_bytes(b"\x00" * 20)
    with pytest.raises(CheckpointError, match=r"model\.safetensors: cannot read"):
        load_checkpoint(folder, layout)
    (folder / "config.json").write_text("{\n  oops")
    with pytest.raises(CheckpointError, match=r"config.json:2:3: invalid JSON"):
        load_checkpoint(folder, layout)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"method": "cql-star-star"}, "method: unknown 'cql-star-star'"),
        ({"layout": "moon"}, "layout: unknown 'moon'"),
        ({"envs": 0}, "envs: must be at least 1"),
        ({"gamma_upper": 1.0}, r"gamma_upper: must be in \[0, 1\)"),
        ({"lr": 0.0}, "lr: must be positive"),
        ({"online_steps": -1}, "online_steps: must be non-negative"),
        ({"eps_start": 2.0}, "eps_start"),
    ],
)
def test_config__invalid_fields_are_named(change, words, tmp_path):
    with pytest.raises(ConfigError, match=words):
        replace(tiny("cql", tmp_path), **change).validate()


def test_config__cli_reports_a_bad_field(tmp_path, capsys):
    from benchmark.cli import main

    assert main(["train", "cql", "--layout", "moon", "--out", str(tmp_path)]) == 2
    assert "layout: unknown 'moon'" in capsys.readouterr().err


def test_expert_transitions__follow_the_paper_rewards_and_segments():
    layout = load_layout("cross")
    ds = datasets.load("recallgrid/cross/greedy-v0")
    upper, lower = expert_transitions(layout, METHODS["cql"], ds, EPISODES, period=30)
    cols = ds.step_arrays()
    # One lower transition per step; the greedy expert never recalls.
    assert len(lower["action"]) == len(cols["action"])
    # Each reached subgoal pays 1 + 0.1 r; every greedy segment ends with its pickup.
    picks = cols["picked"] >= 0
    assert np.allclose(lower["reward"][picks], 1 + 0.1 * cols["reward"][picks])
    assert np.allclose(lower["reward"][~picks], 0.1 * cols["reward"][~picks])
    # Upper: one segment per pickup (Cross arms are 7 steps < n = 30); R_u = sum r + 0.1 gs.
    assert len(upper["action"]) == int(picks.sum())
    ep_return = sum(ds.episodes.column("return").to_pylist())
    gs_total = sum(ds.episodes.column("success").to_pylist())  # inventory ends >= goal
    assert upper["reward"].sum() == pytest.approx(ep_return, abs=0.1 * 4 * len(ds) + 1e-3)
    assert gs_total > 0
    mr_upper, _ = expert_transitions(layout, METHODS["ip-mr"], ds, EPISODES, period=30)
    assert np.all(mr_upper["reward"] >= -1e-6)  # progress only: greedy never loses inventory


def test_score__a_checkpoint_is_scored_through_the_isolation(tmp_path):
    folder = Trainer(tiny("cql-r", tmp_path / "ckpt"), progress=False).run()
    doc = score(str(folder), "cross", out=tmp_path / "score", episodes=6, workers=1, quiet=True,
                record=False)  # fmt: skip
    s = doc["layouts"]["cross"]
    assert s["episodes"] == 6 and s["statuses"]["ok"] == 6
    assert s["low_success_rate"] is not None  # subgoals are reported
    layout = load_layout("cross")
    policy = load_checkpoint(folder, layout)
    # Replaying the same maps in-process gives the same success as the isolated scorer.
    wins = 0
    for m in load_evalset("cross").maps[:6]:
        state = init_state(layout, [m])
        policy.reset({}, {})
        while not state.done[0]:
            obs = observe(state)
            step(state, np.array([policy.act({k: v[0] for k, v in obs.items()})]))
        wins += bool(state.inventory[0] >= layout.goal_score)
    assert s["success_rate"] == pytest.approx(wins / 6)


def tiny_rl2(out: Path, **kw) -> RL2Config:
    base = dict(iterations=4, bc_steps=3, bc_episodes=4, dataset_episodes=EPISODES, envs=4,
                rollout=8, hidden=16, minibatches=2, epochs=2, eval_every=2, eval_maps=4,
                checkpoint_every=2, layout="cross")  # fmt: skip
    return RL2Config(out=out, **(base | kw))


def test_rl2__trains_resumes_exactly_and_is_scored_through_the_isolation(tmp_path):
    whole = RL2Trainer(tiny_rl2(tmp_path / "whole"), progress=False).run()
    split = RL2Trainer(tiny_rl2(tmp_path / "split"), progress=False)
    split.run(stop_at=5)  # inside PPO, after behavioural cloning
    assert (
        json.loads((tmp_path / "split" / "config.json").read_text())["training"]["complete"]
        is False
    )
    RL2Trainer(tiny_rl2(tmp_path / "split", resume=True), progress=False).run()
    assert (whole / "model.safetensors").read_bytes() == (
        tmp_path / "split" / "model.safetensors"
    ).read_bytes()
    # The checkpoint, loaded as a submission, acts as the trainer's own actor does.
    layout = load_layout("cross")
    policy = load_checkpoint(whole, layout)
    m = load_evalset("cross").maps[0]
    state = init_state(layout, [m])
    actor = RL2Actor(layout, policy.actor.net, 1)
    policy.reset({}, {})
    while not state.done[0]:
        obs = observe(state)
        a = policy.act({k: v[0] for k, v in obs.items()})
        assert a == int(actor.greedy(obs)[0])
        step(state, np.array([a]))
    doc = score(str(whole), "cross", episodes=3, workers=1, quiet=True, record=False)
    s = doc["layouts"]["cross"]
    assert s["statuses"]["ok"] == 3 and s["low_success_rate"] is None  # no subgoals: n/a


def test_rl2__bad_config_is_named(tmp_path):
    with pytest.raises(ConfigError, match="minibatches: must divide envs"):
        tiny_rl2(tmp_path, envs=5).validate()
    with pytest.raises(ConfigError, match="layout: unknown 'moon'"):
        tiny_rl2(tmp_path, layout="moon").validate()
