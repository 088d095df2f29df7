"""The Ray backend of the executor, against a Ray started here: same results as the local one,
in order, after a worker dies, and for the scorer's files."""

from __future__ import annotations

import json
import os
import signal
import sys
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from benchmark.executor import get_executor  # noqa: E402
from benchmark.executor.ray_backend import RayExecutor  # noqa: E402
from benchmark.scoring import score  # noqa: E402

# The workers cannot import this module by name (pytest puts tests/ on the driver's path only):
# its functions travel by value.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    os.environ.pop("RAY_ADDRESS", None)
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def square(x: int) -> int:
    return x * x


def dies_once(item: tuple[str, int]) -> int:
    """SIGKILLs its own worker on the first attempt at item 2 (a marker file says it was done)."""
    marker, x = Path(item[0]), item[1]
    if x == 2 and not marker.exists():
        marker.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return x * 10


def always_dies(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def test_map__equals_local_in_order():
    items = list(range(23))
    executor = get_executor(2, "ray")
    try:
        assert isinstance(executor, RayExecutor)
        got = list(executor.map(square, items))
        again = list(executor.map(square, items[::-1], desc="squares"))
    finally:
        executor.close()
    local = get_executor(2, "local")
    try:
        want = list(local.map(square, items))
    finally:
        local.close()
    assert got == want == [x * x for x in items]
    assert again == want[::-1]
    assert ray.is_initialized()  # a Ray it did not start is left running


def test_map__killed_worker_is_retried(tmp_path):
    marker = tmp_path / "killed"
    items = [(str(marker), x) for x in range(5)]
    executor = get_executor(2, "ray")
    try:
        got = list(executor.map(dies_once, items))
    finally:
        executor.close()
    assert marker.exists()  # it did die once
    assert got == [0, 10, 20, 30, 40]


def test_map__worker_dying_every_time_is_a_broken_pool():
    executor = get_executor(2, "ray")
    try:
        results = executor.map(always_dies, [0, 1, 2])
        assert next(results) == 0
        with pytest.raises(BrokenProcessPool, match="died 4 times"):
            next(results)
    finally:
        executor.close()


def test_get_executor__unknown_backend_refused(monkeypatch):
    with pytest.raises(ValueError, match=r"unknown executor 'nosuch'.*local, ray"):
        get_executor(2, backend="nosuch")
    monkeypatch.setenv("RECALLGRID_EXECUTOR", "nosuch")
    with pytest.raises(ValueError, match=r"RECALLGRID_EXECUTOR"):
        get_executor(2)
    monkeypatch.setenv("RECALLGRID_EXECUTOR", "ray")
    assert isinstance(get_executor(2), RayExecutor)


def _summary(path: Path) -> dict:
    doc = json.loads((path / "summary.json").read_text())
    doc.pop("files", None)  # digests of the recordings, which hold wall-clock times
    return doc


@pytest.mark.parametrize("policy", ["belief", "greedy"])
def test_score__ray_files_equal_local(policy, tmp_path):
    runs = {}
    for backend in ("local", "ray"):
        out = tmp_path / backend
        score(
            policy,
            "cross",
            out=out,
            episodes=4,
            workers=2,
            record=False,
            quiet=True,
            batch=False,
            executor=backend,
        )
        runs[backend] = out
    assert _summary(runs["ray"]) == _summary(runs["local"])
    ray_rows = (runs["ray"] / "episodes.parquet").read_bytes()
    assert ray_rows == (runs["local"] / "episodes.parquet").read_bytes()
