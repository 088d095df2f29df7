"""Throughput of `recallgrid datasets build` for the greedy expert: transitions (steps) per second.

    python scripts/bench_datasets.py [--episodes 1000] [--workers 1] [--repeats 3]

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
import tempfile
import time

from benchmark import datasets
from benchmark.maps.layouts import LAYOUT_NAMES

TARGET = 200_000  # greedy transitions per second (issue 5)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=datasets.DEFAULT_EPISODES)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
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


if __name__ == "__main__":
    main()
