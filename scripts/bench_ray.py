"""Ray's overhead against local processes on this machine, side by side in one run (issue 14).

1. Scoring greedy on all 640 maps (4 layouts x 160, 2 workers, no recording), map by map so
   that every map is a task of the executor (lockstep play of batched policies does not use the
   executor at all, so it is the same with either; it is timed once, for scale).
2. Building one dataset (``recallgrid/cross/greedy-v0``, ``--episodes``, 2 workers).

Each Ray figure is given twice: as a command pays it (a Ray started by the executor and shut
down at the command's exit, its workers importing the package afresh) and on a Ray kept running
(started once before, as ``ray start`` or a cluster gives), which is what a task costs. The
target is Ray at most 1.5x local. Each side's wall time is the best of ``--repeats``,
alternating the sides; the results are checked equal across the sides.

    python scripts/bench_ray.py [--repeats 2] [--episodes 2000]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmark import datasets
from benchmark.scoring import score

TARGET = 1.5  # Ray's wall time over local's, at most
DATASET = "recallgrid/cross/greedy-v0"


def score_run(executor: str) -> tuple[float, Any]:
    t = time.perf_counter()
    doc = score(
        "greedy", "all", workers=2, record=False, quiet=True, batch=False, executor=executor
    )
    return time.perf_counter() - t, doc["layouts"]


def lockstep_run() -> float:
    t = time.perf_counter()
    score("greedy", "all", workers=2, record=False, quiet=True)
    return time.perf_counter() - t


def build_run(executor: str, episodes: int) -> tuple[float, Any]:
    with tempfile.TemporaryDirectory() as cache:
        t = time.perf_counter()
        folder = datasets.build(DATASET, episodes, cache, workers=2, executor=executor)
        dt = time.perf_counter() - t
        digest = {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*"))
            if p.is_file()
        }
    return dt, digest


def best(fn: Callable[[], tuple[float, Any]], repeats: int, results: list[Any]) -> float:
    times = []
    for _ in range(repeats):
        dt, result = fn()
        times.append(dt)
        results.append(result)
    return min(times)


def side_by_side(name: str, run: Callable[[str], tuple[float, Any]], repeats: int) -> bool:
    """Local, Ray as a command starts it, and a kept Ray; prints the ratios; True if in target."""
    import ray

    def started(executor: str) -> tuple[float, Any]:
        """A run on a Ray it starts, and that Ray's shutdown (at a command's exit)."""
        t = time.perf_counter()
        _, result = run(executor)
        ray.shutdown()
        return time.perf_counter() - t, result

    results: list[Any] = []
    local = cold = float("inf")
    for _ in range(repeats):  # alternating the sides
        local = min(local, best(lambda: run("local"), 1, results))
        cold = min(cold, best(lambda: started("ray"), 1, results))
    ray.init(num_cpus=2, include_dashboard=False)  # kept for the runs below, as `ray start` does
    try:
        best(lambda: run("ray"), 1, results)  # its workers' first tasks: imports, policy start
        kept = best(lambda: run("ray"), repeats, results)
    finally:
        ray.shutdown()
    same = all(r == results[0] for r in results)
    ok = cold / local <= TARGET and same
    print(
        f"{name}: local {local:.2f} s; Ray started by the command {cold:.2f} s "
        f"({cold / local:.2f}x); Ray kept running {kept:.2f} s ({kept / local:.2f}x); "
        f"results {'identical' if same else 'DIFFERENT'}; target <= {TARGET}x: "
        f"{'met' if ok else 'MISSED'}"
    )
    return ok


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--episodes", type=int, default=2000, help="episodes of the dataset")
    args = p.parse_args()
    os.environ.pop("RAY_ADDRESS", None)  # a Ray of this machine, not a cluster's
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as cache:
        datasets.build(DATASET, 20, cache, workers=1)  # numba warm-up
    print(f"(greedy in lockstep, which uses no executor: {lockstep_run():.2f} s)")
    import ray

    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False)
    t1 = time.perf_counter()
    ray.shutdown()
    t2 = time.perf_counter()
    print(f"(a Ray of 2 CPUs alone: ray.init {t1 - t0:.2f} s, ray.shutdown {t2 - t1:.2f} s)")
    ok = side_by_side("score greedy, 640 maps map by map", score_run, args.repeats)
    ok &= side_by_side(
        f"build {DATASET}, {args.episodes} episodes",
        lambda e: build_run(e, args.episodes),
        args.repeats,
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
