"""The overhead of recording: greedy episodes played, then played and recorded (MCAP + RRD).

    python scripts/bench_recording.py --episodes 640 --layout maze

Prints the time to play the episodes into ``EpisodeLog``s (as the scorer does), the time to
play and record them, and their ratio (target: at most 2).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmark.env import RecallGridEnv
from benchmark.episode import EpisodeLog
from benchmark.experts import GreedyExpert
from benchmark.generator import generate_map
from benchmark.layouts import load_layout
from benchmark.recording import RunRecorder


def play(env: RecallGridEnv, policy: GreedyExpert, m, index: int) -> EpisodeLog:
    """One episode of ``policy`` on map ``m``, logged the way the scorer logs it."""
    obs, info = env.reset(options={"map": m})
    log = EpisodeLog(
        meta={
            "layout": env.layout.name,
            "map_index": index,
            "map_seed": m.seed,
            "policy": "greedy",
        },
        start_cell=m.start_cell,
        item_cells=m.item_cells.tolist(),
        item_types=m.item_types.tolist(),
        hidden_values=m.values.tolist(),
        optimal_length=0,
    )
    policy.reset(obs, info)
    while True:
        a = policy.act(obs)
        log.observations.append(obs)
        obs, reward, terminated, truncated, info = env.step(a)
        log.add_step(a, reward, policy.subgoal(), info, int(env.state.pos[0]))
        if terminated or truncated:
            log.success = bool(terminated)
            break
    log.observations.append(obs)
    return log


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=640)
    p.add_argument("--layout", default="maze")
    p.add_argument("--repeats", type=int, default=3, help="best of this many timings")
    p.add_argument("--no-rrd", action="store_true")
    args = p.parse_args()

    layout = load_layout(args.layout)
    maps = [generate_map(layout, s) for s in range(args.episodes)]
    env, policy = RecallGridEnv(layout), GreedyExpert(layout)
    play(env, policy, maps[0], 0)  # compile the kernels first

    play_s, rec_s = [], []
    for _ in range(args.repeats):
        t = time.perf_counter()
        logs = [play(env, policy, m, i) for i, m in enumerate(maps)]
        play_s.append(time.perf_counter() - t)
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            rec = RunRecorder(
                Path(tmp), "bench", {"policy": "greedy"}, rrd=not args.no_rrd, layout=layout
            )
            for i, m in enumerate(maps):
                rec.add_episode(play(env, policy, m, i))
            rec.close()
            rec_s.append(time.perf_counter() - t)
            sizes = {f.name: f.stat().st_size for f in Path(tmp).iterdir()}
    steps = sum(len(e.actions) for e in logs)
    best_play, best_rec = min(play_s), min(rec_s)
    print(f"{args.episodes} greedy episodes on {args.layout}, {steps} steps")
    print(f"play:          {best_play:.3f} s")
    print(f"play + record: {best_rec:.3f} s  (files: {sizes})")
    print(f"ratio:         {best_rec / best_play:.2f}x")


if __name__ == "__main__":
    main()
