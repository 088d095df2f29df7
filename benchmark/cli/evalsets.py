"""``recallgrid evalsets``: verify (or rebuild) the committed evaluation sets."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.cli.console import console
from benchmark.maps.layouts import LAYOUT_NAMES


def run(args: argparse.Namespace) -> int:
    from benchmark.scoring.evalsets import EvalSetError, data_dir, load_evalset, write_evalsets

    if args.action == "build":
        for name, digest in write_evalsets(Path(args.dir) if args.dir else None).items():
            console.print(f"{digest}  {name}")
        return 0
    try:
        for lay in LAYOUT_NAMES:
            e = load_evalset(lay, Path(args.dir) if args.dir else data_dir())
            console.print(f"ok  {e.name}  {len(e.maps)} maps  {e.sha256}")
    except EvalSetError as e:
        console.print(f"[red]{e}[/red]")
        return 1
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("evalsets", help="verify (default) or rebuild the evaluation sets")
    s.add_argument("action", nargs="?", default="verify", choices=["verify", "build"])
    s.add_argument("--dir", default=None)
    s.set_defaults(fn=run)
