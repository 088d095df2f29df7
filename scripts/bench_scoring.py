"""Scoring speed on this machine, each figure side by side with its reference in one run.

1. The sandbox (issue #12): greedy on all 640 maps (no recording, 2 workers), map by map, with
   the kernel sandbox and with a plain process (``--no-sandbox``); the time from starting a
   policy process to its first action, sandboxed and bare. Targets: at most 1.2x slower; at most
   0.5 s more to the first action.
2. Play through the sandbox (issue #13), one policy process, its start excluded: policy steps
   per second of the built-in ``random`` on the 160 Cross maps in lockstep (``act_batch``, one
   frame a step for every map) and map by map (``act``, one round trip a step, on one CPU with
   the policy's process as in the scorer's pool workers). Targets: at least 200,000 and 20,000
   steps/s.
3. Whole runs (issue #13), start-up included: ``random`` on the 160 Cross maps and one
   committed checkpoint on its layout's 160 maps, lockstep against map by map (2 workers).
   Target: at most 3 s for a checkpoint.

Wall times are best of ``--repeats``, alternating the sides.

    python scripts/bench_scoring.py [--repeats 2] [--starts 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from benchmark.envs import RecallGridEnv
from benchmark.scoring import Limits, score
from benchmark.scoring.evalsets import load_evalset
from benchmark.scoring.play import Chunk, play_episode, play_lockstep
from benchmark.scoring.sandbox import PolicyProcess

CHECKPOINT = str(Path(__file__).resolve().parents[1] / "checkpoints" / "cross" / "cql" / "seed0")


def score_time(sandbox: bool, workers: int, batch: bool = False) -> float:
    t = time.perf_counter()
    doc = score(
        "greedy", "all", workers=workers, record=False, quiet=True, sandbox=sandbox, batch=batch
    )
    assert all(s["success_rate"] == 1.0 for s in doc["layouts"].values())
    return time.perf_counter() - t


def play_time(policy: str, layout: str, batch: bool) -> tuple[float, int]:
    """(wall seconds, policy steps) of scoring ``policy`` on a layout's 160 maps."""
    t = time.perf_counter()
    doc = score(policy, layout, workers=2, record=False, quiet=True, batch=batch)
    s = doc["layouts"][layout]
    return time.perf_counter() - t, round(s["mean_steps"] * s["episodes"])


def sandboxed_play(policy: str, layout: str, batch: bool) -> float:
    """Policy steps per second of playing a layout's 160 maps through one sandboxed policy
    process, its start excluded."""
    evalset = load_evalset(layout)
    chunk = Chunk(policy, layout, (), Limits(), keep_observations=False)
    cpus = os.sched_getaffinity(0)
    if not batch:  # as the scorer's pool workers play map by map: on one CPU with the policy
        os.sched_setaffinity(0, {min(cpus)})
    runner = PolicyProcess(policy, layout, Limits(), True, None)
    env = RecallGridEnv(evalset.layout)
    indices = list(range(len(evalset.maps)))
    try:
        t = time.perf_counter()
        if batch:
            logs = play_lockstep(runner, evalset, indices, chunk)
        else:
            logs = [play_episode(env, runner, evalset, i, chunk) for i in indices]
        dt = time.perf_counter() - t
    finally:
        runner.close()
        os.sched_setaffinity(0, cpus)
    assert all(log.status == "ok" for log in logs), {log.status for log in logs}
    return sum(len(log.actions) for log in logs) / dt


def first_action(sandbox: bool, spec: str = "greedy", args: dict | None = None) -> float:
    env = RecallGridEnv("cross")
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    p = PolicyProcess(spec, "cross", Limits(), sandbox, args)
    p.reset(obs, 5.0)
    p.act(obs, 5.0)
    dt = time.perf_counter() - t
    p.close()
    return dt


def sb3_submission() -> tuple[str, dict] | None:
    """(spec, factory args) of the SB3 example with a tiny model in a folder of its own, or
    None where stable-baselines3 is not installed."""
    import importlib.util
    import shutil
    import tempfile

    if importlib.util.find_spec("stable_baselines3") is None:
        return None
    example = Path(__file__).resolve().parents[1] / "examples" / "sb3_ppo.py"
    folder = Path(tempfile.mkdtemp(prefix="recallgrid-bench-sb3-"))
    shutil.copy(example, folder / example.name)
    spec = importlib.util.spec_from_file_location("sb3_ppo", folder / example.name)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    module.main(["--timesteps", "256", "--n-envs", "1", "--out", str(folder / "tiny.zip")])
    return f"{folder / example.name}:factory", {"model_path": "tiny.zip"}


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
    sb3 = sb3_submission()
    if sb3 is not None:
        t_sb3 = statistics.median(first_action(True, *sb3) for _ in range(3))
        print(f"  SB3 PPO submission (examples/sb3_ppo.py), sandbox   {t_sb3:6.3f} s (median of 3)")
    rates = {
        b: max(sandboxed_play("random", "cross", b) for _ in range(args.repeats)) for b in (1, 0)
    }
    print(
        f"random on the 160 cross maps, one sandboxed process, play only (best of {args.repeats})"
    )
    print(f"  lockstep     {rates[1]:10,.0f} policy steps/s (target >= 200,000)")
    print(f"  map by map   {rates[0]:10,.0f} policy steps/s (target >= 20,000)")
    for policy, layout in (("random", "cross"), (CHECKPOINT, "cross")):
        best: dict[bool, tuple[float, int]] = {}
        for _ in range(args.repeats):
            for batch in (False, True):
                got = play_time(policy, layout, batch)
                best[batch] = min(best.get(batch, got), got)
        name = "random" if policy == "random" else "checkpoint cross/cql/seed0"
        print(f"{name} on the 160 {layout} maps, 2 workers (best of {args.repeats})")
        for batch, label in ((False, "map by map"), (True, "lockstep  ")):
            secs, steps = best[batch]
            print(f"  {label}   {secs:6.2f} s   {steps / secs:10,.0f} policy steps/s")
        print(f"  speed-up     {best[False][0] / best[True][0]:.1f}x")


if __name__ == "__main__":
    main()
