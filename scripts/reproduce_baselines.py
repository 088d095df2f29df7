"""Reproduce the baselines' rows of LEADERBOARD.md: every command behind every number.

    python scripts/reproduce_baselines.py train  # 8 methods + RL² x 8 layouts (-v1, -v0) x 3 seeds
    python scripts/reproduce_baselines.py score  # score every checkpoint on its evaluation set
    python scripts/reproduce_baselines.py check  # re-score every checkpoint, compare (CI runs it)
    python scripts/reproduce_baselines.py times  # training time per (method, layout)
    python scripts/reproduce_baselines.py all    # the three, then `recallgrid leaderboard`

``train`` skips a run whose checkpoint is complete with the same config, and resumes one that
was stopped; runs spread over local processes through ``benchmark.executor`` (one per core),
or over Ray tasks with ``--executor ray``; ``score`` and ``check`` spread the checkpoints the
same way (one task each: a checkpoint plays in lockstep in its task's process).
``score`` re-scores the committed checkpoints from a fresh clone; each run is equivalent to
``recallgrid score checkpoints/<layout>/<method>/seed<S> --layout <layout> --no-record``, and
each training run to ``recallgrid train <method> --layout <layout> --seed <S>`` (RL²:
``recallgrid train rl2 --layout <layout> --seed <S>``) with the defaults of the configs.
Training uses only training seeds; the evaluation maps are never seen before scoring.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from collections.abc import Iterator
from pathlib import Path

from rich.console import Console
from rich.table import Table

from baselines.methods import METHODS, TrainConfig
from baselines.rl2 import RL2Config
from benchmark.executor import get_executor
from benchmark.maps.layouts import BUILTIN_LAYOUTS, split_key

ROOT = Path(__file__).resolve().parent.parent
CHECKPOINTS = Path("checkpoints")  # relative to ROOT, so that committed configs hold no host path
SCORES = ROOT / "leaderboard" / "scores"  # -v0's; -v1's in its v1/ folder
SEEDS = (0, 1, 2)


Config = TrainConfig | RL2Config
METHOD_NAMES = (*METHODS, "rl2")


def configs(methods: list[str], layouts: list[str], seeds: list[int]) -> list[Config]:
    out: list[Config] = []
    for lay in layouts:
        for m in methods:
            for s in seeds:
                folder = CHECKPOINTS / lay / m / f"seed{s}"
                if m == "rl2":
                    out.append(RL2Config(layout=lay, seed=s, out=folder))
                else:
                    out.append(TrainConfig(m, layout=lay, seed=s, out=folder))
    return out


def score_path(cfg: Config) -> Path:
    """Where a run's committed score file is: ``leaderboard/scores[/v<N>]/baselines/<method>/
    <layout>-seed<S>.json``."""
    version = split_key(cfg.layout)[1]
    root = SCORES / f"v{version}" if version else SCORES
    return root / "baselines" / method_of(cfg) / f"{cfg.layout}-seed{cfg.seed}.json"


def method_of(cfg: Config) -> str:
    return cfg.method if isinstance(cfg, TrainConfig) else "rl2"


def label_of(cfg: Config) -> str:
    return cfg.spec.label if isinstance(cfg, TrainConfig) else "RL²"


def _done(cfg: Config) -> bool:
    path = cfg.folder / "config.json"
    if not path.is_file():
        return False
    config = json.loads(path.read_text())
    return bool(config["training"]["complete"]) and config["train"] == cfg.to_dict()


def _train(task: tuple[str, Config]) -> tuple[str, float]:
    """One run, in the folder the sweep was started from (a Ray worker's own working directory
    is where its node's Ray was started); a stopped run (a worker that died) is resumed."""
    from baselines.rl2 import RL2Trainer
    from baselines.train import Trainer

    root, cfg = task
    here = os.getcwd()
    os.chdir(root)
    try:
        cfg.resume = (cfg.folder / "resume.json").is_file()
        if isinstance(cfg, RL2Config):
            RL2Trainer(cfg, progress=False).run()
        else:
            Trainer(cfg, progress=False).run()
        cfg.resume = False
        seconds = json.loads((cfg.folder / "config.json").read_text())["training"]["seconds"]
    finally:
        os.chdir(here)
    return str(cfg.folder), float(seconds)


def train(cfgs: list[Config], workers: int | None, backend: str | None = None) -> None:
    todo = [c for c in cfgs if not _done(c)]
    print(f"{len(cfgs) - len(todo)} of {len(cfgs)} runs already complete; training {len(todo)}")
    executor = get_executor(workers, backend)
    try:
        tasks = [(os.getcwd(), c) for c in todo]
        for folder, seconds in executor.map(_train, tasks, desc="training"):
            print(f"{folder}: {seconds:.1f} s")
    finally:
        executor.close()


def _rescore(task: tuple[str, Config]) -> dict:
    """A committed checkpoint scored on its layout's evaluation set, no recordings, in this
    worker (its lockstep play and its policy process), from the folder the sweep started in."""
    from benchmark.scoring import score

    root, cfg = task
    here = os.getcwd()
    os.chdir(root)
    try:
        return score(str(cfg.folder), cfg.layout, workers=1, record=False, quiet=True)
    finally:
        os.chdir(here)


def rescored(cfgs: list[Config], workers: int | None, backend: str | None) -> Iterator[dict]:
    """Each checkpoint's score document, in order: one task each, spread over the executor
    (a checkpoint plays in lockstep in one process, beside its policy's process)."""
    executor = get_executor(workers, backend)
    try:
        yield from executor.map(_rescore, [(os.getcwd(), c) for c in cfgs])
    finally:
        executor.close()


def score_all(cfgs: list[Config], workers: int | None, backend: str | None = None) -> None:
    for cfg, doc in zip(cfgs, rescored(cfgs, workers, backend), strict=True):
        training = json.loads((cfg.folder / "config.json").read_text())["training"]
        doc |= {
            "method": label_of(cfg),
            "seed": cfg.seed,
            "checkpoint": str(cfg.folder),
            "training_seconds": training["seconds"],
        }
        out = score_path(cfg)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
        s = doc["layouts"][cfg.layout]
        print(
            f"{cfg.layout:>16} {label_of(cfg):>8} seed {cfg.seed}: success "
            f"{s['success_rate']:.3f}, speed {s['speed_wrt_optimal']:.3f}"
        )


def check_all(cfgs: list[Config], workers: int | None, backend: str | None = None) -> int:
    """Re-score every committed checkpoint and compare with its committed score file: the
    number of runs whose metrics differ (each named, with the first field that does)."""
    import time

    from rich.progress import Progress

    bad, t0 = 0, time.perf_counter()
    with Progress(transient=True) as bar:
        task = bar.add_task("re-scoring the committed checkpoints", total=len(cfgs))
        for cfg, doc in zip(cfgs, rescored(cfgs, workers, backend), strict=True):
            committed = score_path(cfg)
            want = json.loads(committed.read_text())["layouts"][cfg.layout]
            got = json.loads(json.dumps(doc["layouts"][cfg.layout]))
            diff = [k for k in sorted(set(want) | set(got)) if want.get(k) != got.get(k)]
            if diff:
                bad += 1
                bar.console.print(
                    f"[red]{committed}: {diff[0]} is {got.get(diff[0])!r} now, "
                    f"{want.get(diff[0])!r} committed[/red]"
                )
            bar.advance(task)
    secs = time.perf_counter() - t0
    print(
        f"{len(cfgs) - bad} of {len(cfgs)} checkpoints re-score to their committed files "
        f"({secs:.0f} s, {secs / max(len(cfgs), 1):.1f} s each)"
    )
    return bad


def times(cfgs: list[Config]) -> None:
    layouts = list(dict.fromkeys(c.layout for c in cfgs))
    table = Table("Method", *layouts, title="training seconds per run: mean (max)")
    for m in dict.fromkeys(method_of(c) for c in cfgs):
        row = []
        for lay in layouts:
            secs = [
                json.loads((c.folder / "config.json").read_text())["training"]["seconds"]
                for c in cfgs
                if method_of(c) == m and c.layout == lay and (c.folder / "config.json").is_file()
            ]
            row.append(f"{statistics.mean(secs):.0f} ({max(secs):.0f})" if secs else "—")
        table.add_row(METHODS[m].label if m in METHODS else "RL²", *row)
    Console().print(table)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("command", choices=("train", "score", "check", "times", "all"))
    p.add_argument("--methods", nargs="+", default=list(METHOD_NAMES), choices=METHOD_NAMES)
    p.add_argument(
        "--layouts",
        nargs="+",
        default=list(BUILTIN_LAYOUTS),
        choices=BUILTIN_LAYOUTS,
        help="layouts (default: all eight, the -v1 four and the archived -v0 four)",
    )
    p.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPUs)")
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default=None,
        help="local processes or Ray tasks (default: $RECALLGRID_EXECUTOR, else local)",
    )
    args = p.parse_args(argv)
    os.chdir(ROOT)
    cfgs = configs(args.methods, args.layouts, args.seeds)
    if args.command in ("train", "all"):
        train(cfgs, args.workers, args.executor)
    if args.command in ("score", "all"):
        score_all(cfgs, args.workers, args.executor)
    if args.command == "check":
        return 1 if check_all(cfgs, args.workers, args.executor) else 0
    if args.command in ("times", "all"):
        times(cfgs)
    if args.command == "all":
        from benchmark.leaderboard import write_leaderboard

        write_leaderboard(ROOT / "leaderboard" / "scores", ROOT / "LEADERBOARD.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
