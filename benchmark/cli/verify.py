"""``recallgrid verify OUT``: re-check a scored run (digests, commitment, replay)."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.cli.console import console
from benchmark.cli.parsing import existing_dir, fail


def run(args: argparse.Namespace) -> int:
    from benchmark.scoring.verify import verify_run

    runs = sorted(p.parent for p in Path(args.out).glob("*/summary.json"))
    if not (Path(args.out) / "summary.json").exists() and runs:
        return fail(
            "recallgrid verify",
            f"argument out: {args.out} holds the runs of a job of several submissions; verify "
            f"each: {', '.join(f'recallgrid verify {r}' for r in runs[:3])}"
            + (" ..." if len(runs) > 3 else ""),
        )
    check = verify_run(args.out)
    for problem in check.problems:
        console.print(f"[red]{problem}[/red]", markup=True, highlight=False)
    if check.ok:
        console.print(
            f"ok  {check.episodes} episodes of {', '.join(check.layouts)} replayed: every score "
            f"in {args.out}/summary.json checks out"
        )
        return 0
    return 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "verify", help="re-check a scored run: digests, a fresh set's commitment, every episode"
    )
    s.add_argument("out", type=existing_dir, help="the run's folder (its --out), with recordings")
    s.set_defaults(fn=run)
