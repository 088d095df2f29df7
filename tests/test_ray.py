"""The Ray backend of the executor, against a Ray started here: same results as the local one,
in order, after a worker dies, for the scorer's files, for many submissions in one job, for a run
resumed under the other backend, and for a training sweep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from test_scoring import INTERRUPT, _cli, _played, _same_outputs  # noqa: E402

from benchmark.cli import main  # noqa: E402
from benchmark.executor import get_executor  # noqa: E402
from benchmark.executor.ray_backend import RayExecutor  # noqa: E402
from benchmark.recording import read_mcap  # noqa: E402
from benchmark.scoring import score  # noqa: E402

# The workers cannot import this module by name (pytest puts tests/ on the driver's path only):
# its functions travel by value.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


pytestmark = pytest.mark.usefixtures("local_ray")  # tests/conftest.py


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


JOB = ["--layout", "cross", "--episodes", "3", "--workers", "2", "--no-record", "--no-sandbox"]


def test_score_cli__many_submissions_one_job_each_as_if_alone(tmp_path):
    """An act-only file submission through Ray and two batched built-ins in lockstep, from the
    command line and a list file: each folder holds the bytes of that submission alone."""
    listing = tmp_path / "job.txt"
    listing.write_text(f"# the job\ngreedy\n\n  {INTERRUPT}  # a file submission\n")
    argv = ["score", "belief", "--submissions", str(listing), *JOB, "--executor", "ray"]
    assert main([*argv, "--out", str(tmp_path / "job")]) == 0
    names = {"belief": "belief", "greedy": "greedy", INTERRUPT: "interrupt"}
    assert sorted(p.name for p in (tmp_path / "job").iterdir()) == sorted(names.values())
    for spec, name in names.items():
        alone = tmp_path / "alone" / name
        assert main(["score", spec, *JOB, "--out", str(alone)]) == 0  # locally, by itself
        for f in ("summary.json", "episodes.parquet"):
            assert (tmp_path / "job" / name / f).read_bytes() == (alone / f).read_bytes(), f


@pytest.mark.parametrize(
    ("lines", "words"),
    [
        ("greedy\n\nbelief random\n", ["job.txt:3", "one submission"]),
        ("# nothing\n", ["job.txt", "lists no submission"]),
        ("greedy\nnosuch.py:make\n", ["job.txt:2", "no file nosuch.py"]),
        ("greedy\nnot a:spec\n", ["job.txt:2"]),
        ("greedy\nnosuch\n", ["job.txt:2", "expected a built-in"]),
        ("greedy\ngreedy\n", ["'greedy' and 'greedy'", "greedy/"]),
    ],
)
def test_score_cli__a_bad_job_is_one_line_before_any_is_played(lines, words, tmp_path, capsys):
    (tmp_path / "job.txt").write_text(lines)
    argv = ["score", "--submissions", str(tmp_path / "job.txt"), "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("recallgrid score: error: "), err
    assert all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


def test_score_cli__a_job_refuses_to_overwrite_any_of_its_folders(tmp_path, capsys):
    argv = ["score", "greedy", "random", *JOB, "--out", str(tmp_path / "job")]
    (tmp_path / "job" / "random").mkdir(parents=True)
    (tmp_path / "job" / "random" / "summary.json").write_text("{}")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "random/summary.json" in err and "--force" in err
    assert not (tmp_path / "job" / "greedy").exists()  # refused before greedy was played
    assert main([*argv, "--name", "x"]) == 2
    assert "--name" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0
    assert (
        json.loads((tmp_path / "job" / "random" / "summary.json").read_text())["name"] == "random"
    )


def test_resume__a_run_killed_under_local_resumes_under_ray(tmp_path, monkeypatch):
    """Killed (SIGKILL) at map 3 of 8 with local workers, resumed with Ray's (a Ray of the
    resuming scorer's own): only the missing maps are played, and every file is what an
    uninterrupted local run writes."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out, clean, name = tmp_path / "run", tmp_path / "clean", "interrupt-cross"
    rc, text = _cli(tmp_path, out, "cross", 8, 2, "--executor", "local", kill_at=3, played="p1")
    assert rc == -signal.SIGKILL, text
    assert (out / "recordings" / f"{name}.mcap.part").exists()
    recovered = {
        e.meta["map_index"] for e in read_mcap(out / "recordings" / f"{name}.mcap.part")[1]
    }
    rc, text = _cli(tmp_path, out, "cross", 8, 2, "--executor", "ray", "--resume", played="p2")
    assert rc == 0, text
    assert "Started a local Ray instance" in text  # the missing maps were Ray tasks
    assert sorted(_played(tmp_path / "p2")) == sorted(set(range(8)) - recovered)
    rc, text = _cli(tmp_path, clean, "cross", 8, 2, "--executor", "local", played="p3")
    assert rc == 0, text
    _same_outputs(out, clean, name)


def _sweep_script():
    """scripts/reproduce_baselines.py as a module, sent to the workers by value (as a script's
    own functions are when it is run)."""
    import importlib.util

    path = Path(__file__).parent.parent / "scripts" / "reproduce_baselines.py"
    spec = importlib.util.spec_from_file_location("reproduce_baselines", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["reproduce_baselines"] = module  # the local pool's workers import it by name
    spec.loader.exec_module(module)
    ray.cloudpickle.register_pickle_by_value(module)
    return module


def test_sweep__ray_checkpoints_equal_local(tmp_path, monkeypatch):
    """Two tiny runs (the smallest budget a config takes: no expert data, two online steps), by
    `reproduce_baselines.train` on local processes and on Ray, each from its own folder with the
    sweep's relative checkpoint paths: the same weights, configs and curves, but for wall time."""
    from baselines.methods import TrainConfig

    sweep = _sweep_script()
    monkeypatch.syspath_prepend(str(Path(sweep.__file__).parent))
    tiny = dict(bc_steps=0, offline_steps=0, online_steps=2, envs=1, batch_size=4, hidden=1,
                eval_every=1, eval_maps=1, checkpoint_every=1, replay=1)  # fmt: skip
    seeds = (0, 1)
    for backend in ("local", "ray"):
        (tmp_path / backend).mkdir()
        monkeypatch.chdir(tmp_path / backend)
        cfgs = [
            TrainConfig("base", layout="cross", seed=s, out=Path(f"seed{s}"), **tiny) for s in seeds
        ]
        sweep.train(cfgs, 2, backend)

    def wall_time_out(folder, name):
        if name == "config.json":
            doc = json.loads((folder / name).read_text())
            doc["training"].pop("seconds")
            return doc
        if name == "curves.csv":  # its last column is the wall time
            return [row.rsplit(",", 1)[0] for row in (folder / name).read_text().splitlines()]
        return (folder / name).read_bytes()

    for s in seeds:
        local, on_ray = tmp_path / "local" / f"seed{s}", tmp_path / "ray" / f"seed{s}"
        names = sorted(p.name for p in local.iterdir())
        assert names == sorted(p.name for p in on_ray.iterdir())
        assert {"config.json", "model.safetensors"} <= set(names)
        for name in names:
            assert wall_time_out(local, name) == wall_time_out(on_ray, name), (s, name)
    seed0, seed1 = (tmp_path / "ray" / f"seed{s}" / "model.safetensors" for s in seeds)
    assert seed0.read_bytes() != seed1.read_bytes()


KEPT = """
import ray
from benchmark.executor import get_executor
first = get_executor(2, "ray")
assert list(first.map(abs, [-1, -2])) == [1, 2]
first.close()
address = ray.get_runtime_context().gcs_address
second = get_executor(2, "ray")
assert list(second.map(abs, [-3])) == [3]
assert ray.get_runtime_context().gcs_address == address  # the same Ray, not a new one
bigger = get_executor(3, "ray")
assert list(bigger.map(abs, [-4])) == [4]
assert ray.cluster_resources()["CPU"] == 3  # restarted with the CPUs asked for
print("ok")
"""


def test_executor__a_ray_it_starts_is_kept_for_the_next_until_exit(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    done = subprocess.run(
        [sys.executable, "-c", KEPT], env=env, cwd=tmp_path, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]
