"""The examples of examples/ run, each in a reduced form, so that they cannot rot."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _module(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # a dataclass resolves its annotations through it
    spec.loader.exec_module(module)
    return module


def test_sb3_ppo__trains_saves_and_scores_through_the_sandbox(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from benchmark.scoring import score

    # The sandbox reads only the submission's own folder: the file and its model together.
    folder = tmp_path / "submission"
    folder.mkdir()
    example = Path(shutil.copy(EXAMPLES / "sb3_ppo.py", folder))
    model = _module(example).main(
        ["--timesteps", "256", "--n-envs", "2", "--n-steps", "128", "--out", str(folder / "m")]
    )
    assert model == folder / "m.zip" and model.stat().st_size > 0

    summary = score(
        f"{example}:factory",
        "cross",
        episodes=2,
        workers=1,
        record=False,
        quiet=True,
        policy_args={"model_path": "m.zip"},
    )
    cross = summary["layouts"]["cross"]
    assert summary["isolation"]["sandbox"] is True
    assert summary["submission"]["args"] == {"model_path": "m.zip"}
    assert cross["statuses"] == {"ok": 2, "error": 0, "timeout": 0, "invalid": 0}
    assert 0.0 <= cross["success_rate"] <= 1.0
    assert 1 <= cross["mean_steps"] <= 160


def test_sb3_ppo__act_and_act_batch_agree(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    module = _module(EXAMPLES / "sb3_ppo.py")
    out = str(tmp_path / "m.zip")
    model = module.main(["--timesteps", "64", "--n-envs", "1", "--n-steps", "64", "--out", out])
    env = gym.make("RecallGrid/Cross-v0")
    policy = module.factory(env.unwrapped.layout, model_path=str(model))
    observations = [env.reset(seed=s)[0] for s in range(3)]
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    singles = [policy.act(o) for o in observations]
    assert all(0 <= a <= 4 for a in singles)
    assert policy.act_batch(batch).tolist() == singles
    # The policy's features are the training env's observations.
    train_obs, _ = module.make_env().reset(seed=0)
    np.testing.assert_array_equal(policy.features(observations[0]), train_obs)


def test_cleanrl_ppo__trains_on_the_vector_env_and_reports_episodes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    pytest.importorskip("tyro")
    module = _module(EXAMPLES / "cleanrl_ppo.py")
    # 2 updates of 16 slots x 160 steps: every slot finishes at least one episode (horizon 160).
    metrics = module.main(["--total-timesteps", "5120", "--num-envs", "16", "--num-steps", "160"])
    out = capsys.readouterr().out
    assert "charts/episodic_return=" in out and "charts/SPS=" in out
    assert metrics["charts/episodes"] >= 16
    assert -200.0 <= metrics["charts/episodic_return"] <= 20.0
    assert 1 <= metrics["charts/episodic_length"] <= 160
    assert np.isfinite(metrics["losses/value_loss"])


def test_datasets_minari_torch__builds_exports_and_batches(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("minari")
    pytest.importorskip("torch")
    monkeypatch.setenv("RECALLGRID_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    module = _module(EXAMPLES / "datasets_minari_torch.py")
    seen = module.main(["--episodes", "6", "--show", "3", "--batch-size", "16"])
    assert "building recallgrid/cross/greedy-v0 (6 episodes)" in capsys.readouterr().out

    assert (tmp_path / "cache" / "datasets" / "cross" / "greedy-v0" / "metadata.json").is_file()
    assert any((tmp_path / "minari").rglob("metadata.json"))
    assert seen["episodes"] == seen["minari_episodes"] == 6
    assert seen["steps"] == seen["minari_steps"] > 0
    assert len(seen["minari_lengths"]) == 3 and all(n >= 1 for n in seen["minari_lengths"])
    dim = seen["observation_dim"]
    assert seen["batch_shapes"] == ((16, dim), (16,), (16,))
    assert seen["batches"] == -(-seen["steps"] // 16)
    # A second run finds the dataset in the cache and replaces its Minari export.
    again = module.main(["--episodes", "6", "--show", "1", "--batch-size", "16"])
    assert "building" not in capsys.readouterr().out
    assert again["minari_episodes"] == 6
