"""Play the belief planner and the greedy expert on 160 maps per layout and print their metrics.

The maps are those of seeds ``--first-seed + i`` for ``i < --maps``. The default first seed,
1_000_000_000, starts the future evaluation set: use it for the final report only, and tune on
seeds 0..999 (``--first-seed 0``).

    python scripts/bench_belief.py                    # the report: evaluation seeds
    python scripts/bench_belief.py --first-seed 0     # tuning seeds
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from benchmark.envs.env import RecallGridEnv
from benchmark.experts import GreedyExpert, optimal_plan
from benchmark.experts.belief import BeliefPlanner
from benchmark.maps.generator import generate_map
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout
from benchmark.recording import speed_of_path
from benchmark.scoring.metrics import bootstrap_interval

EVAL_FIRST_SEED = 1_000_000_000


def play(layout_name: str, policy_name: str, seeds: list[int], scenarios: int) -> list[dict]:
    """One record (success, steps, recalls, optimal_length) per map seed."""
    layout = load_layout(layout_name)
    env = RecallGridEnv(layout)
    if policy_name == "belief":
        policy: Any = BeliefPlanner(layout, scenarios=scenarios)
    else:
        policy = GreedyExpert(layout)
    records = []
    for seed in seeds:
        m = generate_map(layout, seed)
        obs, info = env.reset(options={"map": m})
        policy.reset(obs, info)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            done = terminated or truncated
        records.append(
            {
                "seed": seed,
                "success": bool(info["is_success"]),
                "steps": int(info["steps"]),
                "recalls": int(info["recalls"]),
                "optimal_length": len(optimal_plan(layout, m)),
            }
        )
    return records


def run(
    layout_name: str, policy_name: str, seeds: list[int], scenarios: int, workers: int
) -> tuple[list[dict], float]:
    """The records of every seed, played over ``workers`` processes, and the wall time."""
    t0 = time.perf_counter()
    if workers <= 1:
        records = play(layout_name, policy_name, seeds, scenarios)
    else:
        chunks = [seeds[w::workers] for w in range(workers)]
        with ProcessPoolExecutor(workers) as pool:
            n = len(chunks)
            parts = pool.map(play, [layout_name] * n, [policy_name] * n, chunks, [scenarios] * n)
            records = sorted((r for p in parts for r in p), key=lambda r: r["seed"])
    return records, time.perf_counter() - t0


def summary(records: list[dict]) -> dict[str, float]:
    success = np.array([r["success"] for r in records])
    speed = np.array(
        [speed_of_path(r["success"], r["steps"], r["optimal_length"]) for r in records]
    )
    lo, hi = bootstrap_interval(speed)
    return {
        "success": float(success.mean()),
        "speed": float(speed.mean()),
        "speed_lo": lo,
        "speed_hi": hi,
        "steps": float(np.mean([r["steps"] for r in records])),
        "recalls": float(np.mean([r["recalls"] for r in records])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=EVAL_FIRST_SEED)
    parser.add_argument("--maps", type=int, default=160, help="maps per layout")
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUT_NAMES))
    parser.add_argument("--scenarios", type=int, default=32, help="the planner's K")
    parser.add_argument("--workers", type=int, default=2, help="processes playing maps")
    args = parser.parse_args()
    seeds = [args.first_seed + i for i in range(args.maps)]
    # Compile the planner's kernels once, before the timed runs and the worker processes.
    play(args.layouts[0], "belief", seeds[:1], args.scenarios)
    print(f"maps: seeds {seeds[0]}..{seeds[-1]} ({args.maps} per layout), K={args.scenarios}")
    header = f"{'layout':<17} {'policy':<7} {'success':>7} {'speed [95% CI]':>22}"
    print(header + f" {'steps':>7} {'recalls':>7} {'time s':>7}")
    total = 0.0
    for layout_name in args.layouts:
        for policy_name in ("belief", "greedy"):
            records, wall = run(layout_name, policy_name, seeds, args.scenarios, args.workers)
            total += wall if policy_name == "belief" else 0.0
            s = summary(records)
            ci = f"{s['speed']:.3f} [{s['speed_lo']:.3f}, {s['speed_hi']:.3f}]"
            print(
                f"{layout_name:<17} {policy_name:<7} {s['success']:>7.3f} {ci:>22} "
                f"{s['steps']:>7.2f} {s['recalls']:>7.2f} {wall:>7.1f}"
            )
    print(f"belief planner wall time, all layouts: {total:.1f} s ({args.workers} workers)")


if __name__ == "__main__":
    main()
