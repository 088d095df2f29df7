"""Performance figures of the environment core (issue: environment). Prints, does not assert.

python scripts/bench_core.py
"""

from __future__ import annotations

import time

import gymnasium as gym
import minigrid  # noqa: F401  (registers MiniGrid ids)
import numpy as np

import benchmark  # noqa: F401  (registers RecallGrid ids)
from benchmark.experts import optimal_plan
from benchmark.generator import generate_map
from benchmark.layouts import LAYOUT_NAMES, load_layout
from benchmark.rules import init_state, step


def single_env_steps_per_s(env_id: str, n: int = 100_000) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    t = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t)


def batched_steps_per_s(batch: int, layout: str = "maze", seconds: float = 2.0) -> float:
    lay = load_layout(layout)
    maps = [generate_map(lay, s) for s in range(min(batch, 256))]
    state = init_state(lay, [maps[i % len(maps)] for i in range(batch)])
    state.slots["steps"] = -(10**12)  # never truncate: measure steps, not resets
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, (64, batch))  # moves only, so nobody recalls or ends
    step(state, actions[0])
    n, t = 0, time.perf_counter()
    while time.perf_counter() - t < seconds:
        for a in actions:
            step(state, a)
        n += len(actions) * batch
    return n / (time.perf_counter() - t)


def optimal_seconds(layout: str, maps: int = 160) -> float:
    lay = load_layout(layout)
    ms = [generate_map(lay, 1_000_000_000 + i) for i in range(maps)]
    optimal_plan(lay, ms[0])  # compile
    t = time.perf_counter()
    for m in ms:
        optimal_plan(lay, m)
    return time.perf_counter() - t


def main() -> None:
    ours = single_env_steps_per_s("RecallGrid/Maze-v0")
    mg = single_env_steps_per_s("MiniGrid-Empty-8x8-v0", 30_000)
    print(f"single env, gymnasium.make, random actions: RecallGrid/Maze-v0 {ours:,.0f} steps/s")
    print(f"MiniGrid-Empty-8x8-v0 {mg:,.0f} steps/s; ratio {ours / mg:.1f}x (target 20x)")
    for b in (1, 64, 4096):
        print(f"batched core, batch {b:>4}: {batched_steps_per_s(b):,.0f} steps/s")
    for lay in LAYOUT_NAMES:
        s = optimal_seconds(lay)
        print(f"optimal expert {lay:>16}: 160 maps in {s:.3f} s ({160 / s:,.0f} maps/s)")


if __name__ == "__main__":
    main()
