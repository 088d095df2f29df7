"""A model of scoring on a Ray cluster: costs measured here, wall times predicted for 1-64 nodes.

It measures on this machine, on a Ray of 2 CPUs it starts (kept running, as ``ray start`` or a
cluster gives; its start is not counted, since a cluster's is paid once, not per job):

- ``dispatch``: the driver's fixed cost per task (submitting it and fetching its result: the
  driver does this for every task, one after another, whatever the cluster's size);
- ``warm``: a fresh worker's first task (importing the package), paid once per node in parallel;
- ``map``: one CPU's time per map of a map-by-map (``act``-only) submission, per layout, from
  scoring 1 and 160 maps on the Ray's workers (greedy and random: a quick policy and one that
  plays to the horizon), so with what a busy node shares its CPUs with;
- ``open``: the scorer checking a submission loads (a policy process started, then closed);
- ``start`` and ``switch``: a worker starting the policy's process, and moving it to another
  layout (once per submission and per layout, on every worker at once);
- ``layout``: the driver's own cost per (submission, layout): summaries, tables, files;
- ``checkpoint``: one committed checkpoint scored on its layout's 160 maps, in lockstep in the
  driver's process (batched policies do not use the executor).

From these it predicts, for nodes of ``--node-cpus`` CPUs (default 2, like this machine):

- re-scoring all 108 committed checkpoints (``checkpoints/<layout>/<method>/seed<S>``), as
  ``reproduce_baselines.py check`` does now (one after another in the driver: no node helps) and
  as it would with one task per checkpoint;
- a job of 100 submissions x 4 layouts (``recallgrid score S1 ... S100 --layout all --executor
  ray``) of map-by-map submissions as costly per map as greedy.

The job is modelled as the command runs it: submissions one after another, and within one its
layouts one after another, each layout's 160 maps as 160 tasks on every free CPU:
``T = warm + sum over submissions [open + start + sum over layouts (layout + switch +
max(160 * dispatch, ceil(160 / CPUs) * map))]``. Assumed: nodes alike, the policy's work the same
per map as here, results small (no recordings), the network's latency hidden by the many tasks
in flight. The 1-node prediction is then checked against a job it runs (greedy and random,
map by map, 4 layouts each, on one shared executor): both are printed, with their ratio.

    python scripts/cluster_model.py [--node-cpus 2] [--submissions 100]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from benchmark.executor import get_executor
from benchmark.maps.layouts import LAYOUT_NAMES
from benchmark.scoring import EVAL_MAPS, Limits, score
from benchmark.scoring.play import open_submission
from benchmark.scoring.sandbox import PolicyProcess

ROOT = Path(__file__).resolve().parent.parent
NODES = (1, 8, 64)
CHECKPOINTS = 108  # 8 methods + RL², x 4 layouts x 3 seeds
TASKS = 1000  # no-op tasks timed for the dispatch cost
HERE = 2  # CPUs of the Ray the measurements run on


def noop(x: int) -> int:
    return x


def warm_up(x: int) -> int:
    import benchmark.scoring.play  # noqa: F401  (what a scoring task's worker imports first)

    return x


def timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def measure() -> dict[str, Any]:
    """Every cost of the model, in seconds (``map``: per layout, per policy)."""
    costs: dict[str, Any] = {}
    executor = get_executor(HERE, "ray")
    try:
        costs["warm"] = timed(lambda: list(executor.map(warm_up, [0, 1])))
        list(executor.map(noop, range(8)))
        costs["dispatch"] = timed(lambda: list(executor.map(noop, range(TASKS)))) / TASKS
    finally:
        executor.close()
    per_map: dict[str, dict[str, float]] = {}
    fixed = []
    executor = get_executor(HERE, "ray")  # one executor, as a job has: its workers kept
    try:
        for policy in ("greedy", "random"):
            per_map[policy] = {}
            _on(executor, policy, "cross", 1)  # the workers start this policy's process
            for lay in LAYOUT_NAMES:
                one = timed(partial(_on, executor, policy, lay, 1))
                whole = timed(partial(_on, executor, policy, lay, EVAL_MAPS))
                # Wall time per map with every CPU busy, times the CPUs: one CPU's per map.
                per_map[policy][lay] = (whole - one) / (EVAL_MAPS - 1) * HERE
                fixed.append(one - per_map[policy][lay])
    finally:
        executor.close()
    costs["map"] = per_map

    def opened() -> None:
        runner = open_submission("greedy", "cross", Limits())[1]
        if runner is not None:
            runner.close()

    costs["open"] = statistics.median(timed(opened) for _ in range(3))
    starts, switches = [], []
    for _ in range(3):
        t = time.perf_counter()
        p = PolicyProcess("greedy", "cross", Limits())
        starts.append(time.perf_counter() - t)
        switches.append(timed(partial(p.switch, "maze")))
        p.close()
    costs["start"], costs["switch"] = statistics.median(starts), statistics.median(switches)
    # A call of one map is the load check + its map + the driver's own cost per layout.
    drv = statistics.median(fixed) - float(costs["open"])
    costs["layout"] = max(drv, 0.0)
    ckpt = []
    for lay in LAYOUT_NAMES:
        for method in ("cql", "rl2"):
            folder = str(ROOT / "checkpoints" / lay / method / "seed0")
            run = partial(score, folder, lay, record=False, quiet=True)
            ckpt.append((method, timed(run)))
    dqn = statistics.mean(t for m, t in ckpt if m != "rl2")
    rl2 = statistics.mean(t for m, t in ckpt if m == "rl2")
    costs["checkpoint"] = (96 * dqn + 12 * rl2) / CHECKPOINTS
    return costs


def _on(executor: Any, policy: str, layout: str, episodes: int) -> None:
    score(policy, layout, episodes=episodes, workers=HERE, record=False, quiet=True,
          batch=False, executor=executor)  # fmt: skip


def job_time(costs: dict, policies: list[str], cpus: int) -> float:
    """Predicted seconds of a job scoring ``policies`` on all layouts over ``cpus`` CPUs."""
    waves = math.ceil(EVAL_MAPS / cpus)
    total = costs["warm"] + len(policies) * (costs["open"] + costs["start"])
    for policy in policies:
        for lay in LAYOUT_NAMES:
            tasks = max(EVAL_MAPS * costs["dispatch"], waves * costs["map"][policy][lay])
            total += costs["layout"] + costs["switch"] + tasks
    return total


def measured_job(policies: list[str], cpus: int) -> float:
    """Seconds of the job run for real on one node: one shared executor, as the command does."""
    executor = get_executor(cpus, "ray")
    try:
        t = time.perf_counter()
        for policy in policies:
            score(policy, "all", workers=cpus, record=False, quiet=True, batch=False,
                  executor=executor)  # fmt: skip
        return time.perf_counter() - t
    finally:
        executor.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--node-cpus", type=int, default=2, help="CPUs of each node (default: 2)")
    p.add_argument("--submissions", type=int, default=100, help="submissions of the big job")
    p.add_argument(
        "--map-ms",
        type=float,
        default=None,
        help="per-map cost of the big job's submissions in ms (default: greedy's, measured)",
    )
    args = p.parse_args()
    import ray

    os.environ.pop("RAY_ADDRESS", None)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; measuring ...")
    ray.init(num_cpus=2, include_dashboard=False)  # kept for every measurement, like a cluster
    try:
        costs = measure()
        greedy = statistics.mean(costs["map"]["greedy"].values())
        random_ = statistics.mean(costs["map"]["random"].values())
        print(
            f"per task (driver): {costs['dispatch'] * 1e3:.2f} ms; a fresh worker's first task: "
            f"{costs['warm']:.2f} s; per map: greedy {greedy * 1e3:.2f} ms, random "
            f"{random_ * 1e3:.2f} ms (layout means); per submission: load check "
            f"{costs['open']:.2f} s, policy process start {costs['start']:.2f} s; per layout: "
            f"switch {costs['switch']:.3f} s, driver {costs['layout']:.3f} s; per checkpoint "
            f"(lockstep, driver): {costs['checkpoint']:.2f} s"
        )
        check = ["greedy", "random"]
        predicted = job_time(costs, check, HERE)
        actual = measured_job(check, HERE)
    finally:
        ray.shutdown()
    print(
        f"check, 1 node of 2 CPUs, greedy + random map by map x 4 layouts x 160 maps: predicted "
        f"{predicted:.1f} s, measured {actual:.1f} s (measured/predicted {actual / predicted:.2f})"
    )
    n, cpus = args.submissions, args.node_cpus
    if args.map_ms is not None:
        costs["map"]["greedy"] = dict.fromkeys(LAYOUT_NAMES, args.map_ms / 1e3)
    per_map = statistics.mean(costs["map"]["greedy"].values()) * 1e3
    print(f"predictions for nodes of {cpus} CPUs (the job's submissions: {per_map:.1f} ms a map):")
    for nodes in NODES:
        slots = nodes * cpus
        job = job_time(costs, ["greedy"] * n, slots)
        serial = CHECKPOINTS * costs["checkpoint"]
        fanned = costs["warm"] + math.ceil(CHECKPOINTS / slots) * costs["checkpoint"]
        print(
            f"  {nodes:>2} node(s), {slots:>3} CPUs: {n} submissions x 4 layouts {job / 60:.1f} "
            f"min; the {CHECKPOINTS} checkpoints {serial / 60:.1f} min as `check` runs now "
            f"(in the driver), {fanned / 60:.1f} min with one task per checkpoint"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
