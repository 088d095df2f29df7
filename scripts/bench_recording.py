"""The overhead of recording: greedy episodes played, then played and recorded (MCAP + RRD).

    python scripts/bench_recording.py                      # all 640 evaluation maps
    python scripts/bench_recording.py --layout maze --episodes 640 --no-scorer

Two measures, each the best of ``--repeats`` timings:

- the scorer (the issue's measure): ``score("greedy", LAYOUT, record=False)`` against
  ``record=True``, wall time, policy in its sandbox, ``--workers`` processes;
- in process (a stricter one): the greedy expert played in this process into ``EpisodeLog``s, as
  the scorer's workers log them, against the same play with each episode recorded as it ends
  (one ``RunRecorder`` per layout). Its wall and CPU times (CPU: this process and its threads,
  rerun's and foxglove's writers included), the recording's cost per episode, and the CPU time
  of recording the played episodes alone, MCAP and RRD apart.

Each prints the ratio of recording to not recording (target: at most 2).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from benchmark.envs.env import RecallGridEnv
from benchmark.experts import GreedyExpert
from benchmark.maps.generator import generate_map
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout
from benchmark.recording import RunRecorder
from benchmark.recording.episode import EpisodeLog
from benchmark.scoring.evalsets import EVAL_MAPS, load_evalset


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


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def in_process(layouts: list[str], episodes: int, repeats: int, rrd: bool) -> None:
    runs = []
    for name in layouts:
        layout = load_layout(name)
        if episodes <= EVAL_MAPS:
            maps = list(load_evalset(name).maps[:episodes])
        else:  # more than an evaluation set: training seeds
            maps = [generate_map(layout, s) for s in range(episodes)]
        env, policy = RecallGridEnv(layout), GreedyExpert(layout)
        play(env, policy, maps[0], 0)  # compile the kernels first
        runs.append((layout, maps, env, policy))

    play_s, rec_s = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), cpu()
        logs = [play(env, pol, m, i) for _, maps, env, pol in runs for i, m in enumerate(maps)]
        play_s.append((time.perf_counter() - w, cpu() - c))
        with tempfile.TemporaryDirectory() as tmp:
            w, c = time.perf_counter(), cpu()
            for layout, maps, env, pol in runs:
                with RunRecorder(
                    Path(tmp), f"bench-{layout.name}", {"policy": "greedy"}, rrd=rrd, layout=layout
                ) as rec:
                    for i, m in enumerate(maps):
                        rec.add_episode(play(env, pol, m, i))
            rec_s.append((time.perf_counter() - w, cpu() - c))
            size = sum(f.stat().st_size for f in Path(tmp).iterdir())
    # The recording alone, of the episodes played above, each file on its own (CPU: the most
    # stable figure on a shared machine).
    alone: dict[str, float] = {}
    for _ in range(repeats):
        for kind in ("mcap", "rrd") if rrd else ("mcap",):
            with tempfile.TemporaryDirectory() as tmp:
                c, k = cpu(), 0
                for layout, maps, _, _ in runs:
                    with RunRecorder(
                        Path(tmp),
                        "alone",
                        {},
                        mcap=kind == "mcap",
                        rrd=kind == "rrd",
                        layout=layout,
                    ) as rec:
                        for ep in logs[k : k + len(maps)]:
                            rec.add_episode(ep)
                    k += len(maps)
                alone[kind] = min(alone.get(kind, float("inf")), cpu() - c)
    steps = sum(len(e.actions) for e in logs)
    (pw, pc), (rw, rc) = min(play_s), min(rec_s)
    print(f"in process: {len(logs)} greedy episodes ({', '.join(layouts)}), {steps} steps")
    print(f"  play:          {pw:.3f} s wall, {pc:.3f} s CPU")
    print(f"  play + record: {rw:.3f} s wall, {rc:.3f} s CPU  ({size / 1e6:.1f} MB of recordings)")
    print(
        f"  recording:     {(rw - pw) / len(logs) * 1e3:.2f} ms wall, "
        f"{(rc - pc) / len(logs) * 1e3:.2f} ms CPU per episode"
    )
    print(f"  ratio:         {rw / pw:.2f}x wall, {rc / pc:.2f}x CPU")
    print(
        "  recording alone: "
        + ", ".join(f"{k} {v / len(logs) * 1e3:.2f} ms" for k, v in alone.items())
        + " CPU per episode"
    )


def scorer(layout: str, workers: int, repeats: int) -> None:
    from benchmark.scoring import score

    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(repeats):
        for record in (False, True):
            with tempfile.TemporaryDirectory() as tmp:
                t = time.perf_counter()
                score("greedy", layout, out=tmp, workers=workers, record=record, quiet=True)
                times[record].append(time.perf_counter() - t)
    off, on = min(times[False]), min(times[True])
    print(f"scorer: greedy on {layout}, {workers} workers")
    print(f"  score --no-record: {off:.2f} s")
    print(f"  score:             {on:.2f} s")
    print(f"  ratio:             {on / off:.2f}x")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout", default="all", choices=[*LAYOUT_NAMES, "all"])
    p.add_argument(
        "--episodes", type=int, default=EVAL_MAPS, help="maps per layout (above 160: training)"
    )
    p.add_argument("--repeats", type=int, default=3, help="best of this many timings")
    p.add_argument("--workers", type=int, default=2, help="the scorer's worker processes")
    p.add_argument("--no-rrd", action="store_true", help="in process: record the MCAP only")
    p.add_argument("--no-scorer", action="store_true", help="skip the scorer's measure")
    args = p.parse_args()
    layouts = list(LAYOUT_NAMES) if args.layout == "all" else [args.layout]
    if not args.no_scorer and args.episodes == EVAL_MAPS:
        scorer(args.layout, args.workers, max(1, args.repeats - 1))
    in_process(layouts, args.episodes, args.repeats, rrd=not args.no_rrd)


if __name__ == "__main__":
    main()
