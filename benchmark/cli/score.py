"""``recallgrid score``: a submission on the evaluation sets."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.cli.console import console
from benchmark.maps.layouts import LAYOUT_NAMES


def run(args: argparse.Namespace) -> int:
    from benchmark.scoring import ResumeError, format_table, score
    from benchmark.scoring.sandbox import Limits, PolicyFailure

    if args.resume and (args.out is None or args.no_record):
        console.print("[red]--resume needs --out and the recordings (no --no-record)[/red]")
        return 2
    limits = Limits(
        step_timeout=args.step_timeout,
        episode_timeout=args.episode_timeout,
        memory_mb=args.memory_mb,
    )
    try:
        doc = score(
            args.policy,
            args.layout,
            out=args.out,
            episodes=args.episodes,
            workers=args.workers,
            limits=limits,
            record=not args.no_record,
            resume=args.resume,
        )
    except PolicyFailure as e:
        console.print(f"[red]refused:[/red] {e}")
        return 2
    except ResumeError as e:
        from rich.markup import escape

        console.print(f"[red]not resumed:[/red] {escape(str(e))}", highlight=False)
        return 2
    console.print(format_table(doc))
    if args.out:
        console.print(f"results in {args.out}/summary.json and {args.out}/episodes.parquet")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("score", help="score a policy on the evaluation sets")
    s.add_argument(
        "policy", help="built-in name, module:factory, file.py:factory or checkpoint dir"
    )
    s.add_argument("--layout", default="all", choices=[*LAYOUT_NAMES, "all"])
    s.add_argument(
        "--out", type=Path, default=None, help="folder for summary, episodes, recordings"
    )
    s.add_argument("--episodes", type=int, default=None, help="first N maps of each set (all 160)")
    s.add_argument("--workers", type=int, default=None, help="worker processes (default: CPUs)")
    s.add_argument("--step-timeout", type=float, default=5.0, help="seconds per action")
    s.add_argument("--episode-timeout", type=float, default=120.0, help="seconds per episode")
    s.add_argument("--memory-mb", type=int, default=4096, help="policy process memory limit")
    s.add_argument("--no-record", action="store_true", help="write no MCAP/Rerun recordings")
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run in --out from its recordings (plays only the missing maps)",
    )
    s.set_defaults(fn=run)
