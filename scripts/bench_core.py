"""Performance figures of the environment core (issues: environment, #16). Prints, does not assert.

python scripts/bench_core.py            # everything
python scripts/bench_core.py --vector   # only the vector env against the core, with a breakdown
"""

from __future__ import annotations

import sys
import time
from typing import Any

import gymnasium as gym
import minigrid  # noqa: F401  (registers MiniGrid ids)
import numpy as np

import benchmark  # noqa: F401  (registers RecallGrid ids)
from benchmark.core.interface import record_dtype
from benchmark.core.observation import observe
from benchmark.core.rules import init_state, reset_slots, step
from benchmark.experts import optimal_plan
from benchmark.maps.generator import draw_maps, generate_map
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout


def single_env_steps_per_s(env_id: str, n: int = 100_000) -> float:
    """Steps per second of this process's CPU time (``time.process_time``), which other work on
    the machine disturbs far less than wall time; on an idle machine the two agree."""
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    t = time.process_time()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return n / (time.process_time() - t)


def side_by_side(rounds: int = 3) -> tuple[float, float]:
    """Best of ``rounds`` alternating runs of each env: the machine is shared, so each side gets
    its least disturbed run, under the same conditions."""
    ours, mg = [], []
    for _ in range(rounds):
        ours.append(single_env_steps_per_s("RecallGrid/Maze-v0", 50_000))
        mg.append(single_env_steps_per_s("MiniGrid-Empty-8x8-v0", 10_000))
    return max(ours), max(mg)


def _best_us(f, n: int, rounds: int = 5) -> float:
    best = float("inf")
    for _ in range(rounds):
        t = time.process_time()
        for _ in range(n):
            f()
        best = min(best, (time.process_time() - t) / n * 1e6)
    return best


def single_env_breakdown(env_id: str = "RecallGrid/Maze-v0") -> dict[str, float]:
    """Microseconds per loop iteration of :func:`single_env_steps_per_s`, by part."""
    env = gym.make(env_id)
    env.reset(seed=0)
    raw = env.unwrapped
    horizon = raw.layout.horizon
    action = np.int64(1)
    env.step(action)  # the env checker's one-off first-step check
    raw.state.slots["steps"] = -(10**12)  # never truncate: time steps alone
    seeds = iter(range(10**6, 2 * 10**6))
    return {
        "env.step": _best_us(lambda: env.step(action), 20_000),
        "action_space.sample": _best_us(env.action_space.sample, 20_000),
        "reset / horizon": _best_us(env.reset, 300) / horizon,
        "of which generate_map": _best_us(lambda: generate_map(raw.layout, next(seeds)), 300)
        / horizon,
    }


def generate_map_us(rounds: int = 5, n: int = 300) -> dict[str, float]:
    """Microseconds of CPU time per ``generate_map`` call, by built-in layout (best of rounds)."""
    out = {}
    for name in LAYOUT_NAMES:
        lay = load_layout(name)
        generate_map(lay, 0)  # compile or load the compiled path
        seeds = iter(range(10**6, 10**7))
        out[name] = _best_us(lambda lay=lay, s=seeds: generate_map(lay, next(s)), n, rounds)
    return out


def batched_steps_per_s(
    batch: int, layout: str = "maze", seconds: float = 2.0, recalls: bool = False
) -> float:
    """Steps per second (CPU time) of the core alone on ``batch`` slots: random moves (and
    recalls if ``recalls``), the horizon pushed away so that no slot ends but at the goal."""
    lay = load_layout(layout)
    maps = [generate_map(lay, s) for s in range(min(batch, 256))]
    state = init_state(lay, [maps[i % len(maps)] for i in range(batch)])
    state.slots["steps"] = -(10**12)  # never truncate: measure steps, not resets
    rng = np.random.default_rng(0)
    # Moves only, so nobody recalls or ends; with a recall every fifth step or so, all but no
    # slot reaches the goal either.
    actions = rng.integers(0, 5 if recalls else 4, (64, batch))
    step(state, actions[0])
    n, t = 0, time.process_time()  # CPU time, as for the single env
    while time.process_time() - t < seconds:
        for a in actions:
            step(state, a)
        n += len(actions) * batch
    return n / (time.process_time() - t)


def vector_env_steps_per_s(
    mode: str = "NEXT_STEP", num_envs: int = 4096, env_id: str = "RecallGrid/Cross-v0"
) -> float:
    """Steps per second (CPU time) of ``gym.make_vec`` over the core, random actions through two
    whole episodes of every slot, autoresets included; as gymnasium's ``benchmark_vector_step``
    counts, a NEXT_STEP slot's reset step is not a step."""
    venv = gym.make_vec(
        env_id, num_envs, vectorization_mode="vector_entry_point", autoreset_mode=mode
    )
    venv.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 5, (2 * venv.unwrapped.layout.horizon, num_envs))
    venv.step(actions[0])  # compile or load the compiled kernel
    venv.reset(seed=0)
    n, waiting, t = 0, 0, time.process_time()
    for a in actions:
        _, _, term, trunc, _ = venv.step(a)
        n += num_envs - waiting
        waiting = int(np.count_nonzero(term | trunc)) if mode == "NEXT_STEP" else 0
    return n / (time.process_time() - t)


def vector_vs_core(num_envs: int = 4096, rounds: int = 3) -> tuple[float, float]:
    """Best of ``rounds`` alternating runs: the vector env (NEXT_STEP, whole episodes, resets
    included) and the core under it (random actions with recalls, every slot live)."""
    ours, core = [], []
    for _ in range(rounds):
        ours.append(vector_env_steps_per_s("NEXT_STEP", num_envs))
        core.append(batched_steps_per_s(num_envs, "cross", 1.0, recalls=True))
    return max(ours), max(core)


def vector_env_breakdown(num_envs: int = 4096, env_id: str = "RecallGrid/Cross-v0") -> dict:
    """Microseconds (CPU time, best of 5) of one batch step of the vector env, by part: the
    parts of a step with no reset, and the resets of a whole episode's worth of slots spread
    over its steps (every slot ends once per ``horizon`` steps, or sooner at the goal)."""
    venv = gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    raw = venv.unwrapped
    state, horizon = raw.state, raw.layout.horizon
    actions = np.random.default_rng(0).integers(0, 5, (64, num_envs))
    venv.step(actions[0])
    state.slots["steps"] = -(10**12)  # no resets in the step parts
    i = iter(range(10**9))
    seeds = np.arange(num_envs)
    maps = draw_maps(raw.layout, seeds)
    transition = step(state, actions[1])
    parts = {
        "vector env step, no reset": _best_us(lambda: venv.step(actions[next(i) % 64]), 50),
        "core step": _best_us(lambda: step(state, actions[next(i) % 64]), 50),
        "observe": _best_us(lambda: observe(state), 50),
        "rewards, flags, info": _best_us(lambda: _outputs(raw, transition), 50),
        "maps drawn (draw_maps)": _best_us(lambda: draw_maps(raw.layout, seeds), 3) / horizon,
        "slots reset (reset_slots)": _best_us(lambda: reset_slots(state, seeds, maps), 3) / horizon,
    }
    return parts


def _outputs(raw: Any, t: np.ndarray) -> tuple:
    """What the vector env's step returns besides the observation, as it builds them."""
    info = raw._info(t["picked"].copy(), t["revealed"].copy())
    return t["reward"].copy(), t["terminated"].copy(), t["truncated"].copy(), info


def print_vector_env(num_envs: int = 4096) -> None:
    ours, core = vector_vs_core(num_envs)
    print(
        f"vector env vs core, {num_envs} Cross-v0 envs, random actions with recalls "
        "(CPU time, best of 3 alternating runs):"
    )
    print(f"  vector env, NEXT_STEP, whole episodes, resets included: {ours:,.0f} steps/s")
    print(f"  core alone, every slot live: {core:,.0f} steps/s")
    verdict = "met" if ours >= 8e6 else "not met"
    print(
        f"  ratio core / vector env {core / ours:.1f}x (target within 3x); "
        f"target >= 8,000,000 steps/s: {verdict}"
    )
    parts = ", ".join(f"{k} {v:.0f}" for k, v in vector_env_breakdown(num_envs).items())
    print(f"  per batch step of {num_envs}, us: {parts}")
    size, copy_us = observation_floor(num_envs)
    print(
        f"  an observation of {num_envs} slots is {size / 1e6:.2f} MB of fresh arrays; "
        f"copying as many bytes takes {copy_us:.0f} us (best of 5), the floor of observe"
    )


def observation_floor(num_envs: int, layout: str = "cross") -> tuple[int, float]:
    """Bytes of one batch observation and microseconds (CPU time) to copy that many bytes into
    new memory: what any observation that owns its memory costs at least."""
    lay = load_layout(layout)
    size = num_envs * record_dtype(lay).itemsize
    src = np.ones(size, np.uint8)
    return size, _best_us(src.copy, 50)


def optimal_seconds(layout: str, maps: int = 160) -> float:
    lay = load_layout(layout)
    ms = [generate_map(lay, 1_000_000_000 + i) for i in range(maps)]
    optimal_plan(lay, ms[0])  # compile
    t = time.perf_counter()
    for m in ms:
        optimal_plan(lay, m)
    return time.perf_counter() - t


def main() -> None:
    if "--vector" in sys.argv[1:]:
        print_vector_env()
        return
    ours, mg = side_by_side()
    print(
        "single env, gymnasium.make, random actions (CPU time, best of 3): "
        f"RecallGrid/Maze-v0 {ours:,.0f} steps/s"
    )
    print(f"MiniGrid-Empty-8x8-v0 {mg:,.0f} steps/s; ratio {ours / mg:.1f}x (target 20x)")
    parts = ", ".join(f"{k} {v:.2f}" for k, v in single_env_breakdown().items())
    print(f"  per RecallGrid step, us: {parts} (best of 5)")
    gen = ", ".join(f"{k} {v:.1f}" for k, v in generate_map_us().items())
    print(f"generate_map, us per map: {gen} (CPU time, best of 5)")
    for b in (1, 64, 4096):
        print(f"batched core, batch {b:>4}: {batched_steps_per_s(b):,.0f} steps/s (CPU time)")
    print_vector_env()
    for mode in ("SAME_STEP",):
        v = vector_env_steps_per_s(mode)
        print(f"vector env, 4096 Cross-v0 envs, {mode}, whole episodes: {v:,.0f} steps/s")
    for lay in LAYOUT_NAMES:
        s = optimal_seconds(lay)
        print(f"optimal expert {lay:>16}: 160 maps in {s:.3f} s ({160 / s:,.0f} maps/s)")


if __name__ == "__main__":
    main()
