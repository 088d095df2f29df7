"""Scoring with the policy's sandbox on and off, side by side on this machine.

Prints, for the greedy expert on all 640 evaluation maps (no recording, 2 workers), the wall time
of a run with the kernel sandbox and of one with a plain process (``--no-sandbox``, the isolation
of earlier releases minus its audit hook), alternated and best of ``--repeats``; then the time
from starting a policy process to its first action, sandboxed and bare (median of ``--starts``).
Targets (issue #12): at most 1.2x slower; start-up at most 0.5 s over a bare process.

    python scripts/bench_scoring.py [--repeats 2] [--starts 7]
"""

from __future__ import annotations

import argparse
import statistics
import time

from benchmark.envs import RecallGridEnv
from benchmark.scoring import Limits, score
from benchmark.scoring.sandbox import PolicyProcess


def score_time(sandbox: bool, workers: int) -> float:
    t = time.perf_counter()
    doc = score("greedy", "all", workers=workers, record=False, quiet=True, sandbox=sandbox)
    assert all(s["success_rate"] == 1.0 for s in doc["layouts"].values())
    return time.perf_counter() - t


def first_action(sandbox: bool) -> float:
    env = RecallGridEnv("cross")
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    p = PolicyProcess("greedy", "cross", Limits(), sandbox)
    p.reset(obs, 5.0)
    p.act(obs, 5.0)
    dt = time.perf_counter() - t
    p.close()
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="runs of each side (best is shown)")
    ap.add_argument("--starts", type=int, default=7, help="policy starts of each side (median)")
    ap.add_argument("--workers", type=int, default=2, help="scoring worker processes")
    args = ap.parse_args()
    times: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(args.repeats):
        for sandbox in (False, True):
            times[sandbox].append(score_time(sandbox, args.workers))
    on, off = min(times[True]), min(times[False])
    print(f"greedy, 640 maps, {args.workers} workers, no recording (wall, best of {args.repeats})")
    print(f"  plain process  {off:6.2f} s")
    print(f"  sandbox        {on:6.2f} s   ratio {on / off:.2f}x (target <= 1.2x)")
    starts = {s: statistics.median(first_action(s) for _ in range(args.starts)) for s in (0, 1)}
    print(f"policy start to first action (median of {args.starts})")
    print(f"  plain process  {starts[0]:6.3f} s")
    print(f"  sandbox        {starts[1]:6.3f} s   +{starts[1] - starts[0]:.3f} s (target <= 0.5 s)")


if __name__ == "__main__":
    main()
