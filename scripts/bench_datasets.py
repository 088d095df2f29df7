"""Throughput of `recallgrid datasets build` for the greedy expert: transitions (steps) per second.

    python scripts/bench_datasets.py [--episodes 1000] [--workers 1] [--repeats 3]
    python scripts/bench_datasets.py --dataset recallgrid/cross/greedy-v0 --episodes 1000000 \
        --workers 2 --executor local|ray

With ``--dataset``, one build of that dataset (no warm-up, no repeats: the wall time includes
starting the workers) in a temporary cache under ``--tmp`` (default /tmp), deleted afterwards;
it prints the wall time, steps/s, the size on disk, the driver's peak resident memory
(``getrusage(RUSAGE_SELF)``: the driver only, never its workers) and the largest peak that a
worker reported for itself, issue 14's bounded-memory build.

Builds each layout's greedy dataset into a temporary cache (after one warm-up build that compiles
the numba kernels) and prints steps/s of the whole build: maps, expert play with observations,
optimal plans, Parquet files, checksums and metadata. The best of ``--repeats`` runs is kept; the
total is all layouts' steps over the sum of their best times, against the target of issue 5
(200,000 steps/s on the 2-core development machine). The load average is printed too: other
processes on the machine slow the build down.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from pathlib import Path

from benchmark import datasets
from benchmark.maps.layouts import LAYOUT_NAMES

TARGET = 200_000  # greedy transitions per second (issue 5)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=datasets.DEFAULT_EPISODES)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--dataset", default=None, help="one build of this dataset id, with memory")
    p.add_argument("--executor", choices=("local", "ray"), default=None)
    p.add_argument("--tmp", default="/tmp", help="where the temporary cache goes")
    args = p.parse_args()
    if args.dataset is not None:
        one_build(args.dataset, args.episodes, args.workers, args.executor, args.tmp)
        return
    total_steps = total_s = 0.0
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as cache:
        datasets.build("recallgrid/cross/greedy-v0", 20, cache, workers=1)  # numba warm-up
        for layout in LAYOUT_NAMES:
            did = f"recallgrid/{layout}/greedy-v0"
            best = float("inf")
            for _ in range(args.repeats):
                t = time.perf_counter()
                path = datasets.build(did, args.episodes, cache, workers=args.workers)
                best = min(best, time.perf_counter() - t)
            steps = json.loads((path / "metadata.json").read_text())["total_steps"]
            total_steps += steps
            total_s += best
            print(f"{did:36s} {steps:8,d} steps {best:6.3f} s {steps / best:10,.0f} steps/s")
    rate = total_steps / total_s
    print(
        f"{'greedy, all layouts':36s} {int(total_steps):8,d} steps {total_s:6.3f} s "
        f"{rate:10,.0f} steps/s (workers={args.workers})"
    )
    verdict = "met" if rate >= TARGET else "NOT met"
    print(
        f"target {TARGET:,} steps/s: {verdict} ({os.cpu_count()} CPUs, load average "
        f"{load:.2f} -> {os.getloadavg()[0]:.2f})"
    )


def one_build(did: str, episodes: int, workers: int, executor: str | None, tmp: str) -> None:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-datasets-", dir=tmp) as cache:
        stats: dict = {}
        t = time.perf_counter()
        path = datasets.build(did, episodes, cache, workers=workers, executor=executor, stats=stats)
        wall = time.perf_counter() - t
        meta = json.loads((path / "metadata.json").read_text())
        size = sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())
    driver = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux
    steps = meta["total_steps"]
    mib = 1 << 20
    print(
        f"{did} {episodes:,} episodes, {steps:,} steps, {stats['parts']:,} parts, "
        f"{size / mib:,.1f} MiB on disk (deleted)"
    )
    print(
        f"executor={executor or os.environ.get('RECALLGRID_EXECUTOR') or 'local'} "
        f"workers={workers}: {wall:,.1f} s wall, {steps / wall:,.0f} steps/s"
    )
    worker = stats["worker_max_rss"]
    print(
        f"peak RSS: driver {driver / mib:,.0f} MiB, largest worker {worker / mib:,.0f} MiB "
        f"({os.cpu_count()} CPUs, load average {load:.2f} -> {os.getloadavg()[0]:.2f})"
    )


if __name__ == "__main__":
    main()
