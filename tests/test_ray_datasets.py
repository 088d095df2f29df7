"""Dataset builds on the Ray executor: each part written by its Ray task, the same files (and so
the same checksums) as a serial and a two-process local build, through the API and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from benchmark import datasets as D  # noqa: E402
from benchmark.cli.datasets import main as datasets_main  # noqa: E402

# The tasks run benchmark.datasets.builder._build_part, which the workers import by name;
# nothing of this module travels to them (tests/test_ray.py ships its own functions by value).
DATASET = "recallgrid/cross/greedy-v0"  # the cheapest expert and layout
EPISODES = 2_500  # three parts: 1,000, 1,000 and 500 episodes


pytestmark = pytest.mark.usefixtures("local_ray")  # tests/conftest.py


def _files(cache: Path) -> dict:
    return json.loads((D.dataset_dir(DATASET, cache) / "metadata.json").read_text())["files"]


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cache = tmp_path_factory.mktemp("serial")
    D.build(DATASET, EPISODES, cache, workers=1, executor="local")
    return cache


def test_build__ray_local_and_serial_give_the_same_parts(
    serial: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    stats: dict = {}
    D.build(DATASET, EPISODES, tmp_path / "ray", workers=2, executor="ray", stats=stats)
    D.build(DATASET, EPISODES, tmp_path / "local", workers=2, executor="local")
    want = _files(serial)
    assert list(want) == [f"{t}/part-0000{k}.parquet" for t in D.TABLES for k in range(3)]
    assert [e["episodes"] for e in want.values()] == [1000, 1000, 500] * 2
    assert _files(tmp_path / "ray") == want  # sizes, SHA-256 and content checksums
    assert _files(tmp_path / "local") == want
    assert stats["parts"] == 3 and stats["worker_max_rss"] > 0
    ours = D.load(DATASET, tmp_path / "ray")
    assert ours.steps.equals(D.load(DATASET, serial).steps)
    assert D.verify(DATASET, tmp_path / "ray").ok
    # $RECALLGRID_EXECUTOR picks Ray when no executor is named.
    monkeypatch.setenv("RECALLGRID_EXECUTOR", "ray")
    D.build(DATASET, EPISODES, tmp_path / "env", workers=2)
    assert _files(tmp_path / "env") == want


def test_cli__build_with_the_ray_executor(
    serial: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--cache", str(tmp_path), "build", DATASET, "--episodes", str(EPISODES)]
    assert datasets_main([*argv, "--workers", "2", "--executor", "ray"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "in 3 parts" in out
    assert _files(tmp_path) == _files(serial)
    with pytest.raises(SystemExit):
        datasets_main([*argv, "--executor", "dask"])
    assert "invalid choice" in capsys.readouterr().err
