"""``recallgrid evalsets``: verify (or rebuild) the committed evaluation sets."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmark.cli.console import console
from benchmark.cli.parsing import fail
from benchmark.maps.layouts import BUILTIN_LAYOUTS


def run(args: argparse.Namespace) -> int:
    from benchmark.scoring.evalsets import data_dir, load_evalset, write_evalsets

    folder = Path(args.dir) if args.dir else None
    if folder is not None and folder.exists() and not folder.is_dir():
        return fail("recallgrid evalsets", f"argument --dir: expected a folder, got {folder}")
    if args.action == "build":
        for name, digest in write_evalsets(folder).items():
            console.print(f"{digest}  {name}")
        return 0
    if folder is not None and not folder.exists():
        return fail("recallgrid evalsets", f"argument --dir: no such folder: {folder}")
    for lay in BUILTIN_LAYOUTS:  # an EvalSetError is reported as a user error (exit 2)
        e = load_evalset(lay, folder or data_dir())
        console.print(f"ok  {e.name}  {len(e.maps)} maps  {e.sha256}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("evalsets", help="verify (default) or rebuild the evaluation sets")
    s.add_argument(
        "action",
        nargs="?",
        default="verify",
        choices=["verify", "build"],
        help="verify: check the sets against their checksums (default); build: write them anew",
    )
    s.add_argument(
        "--dir",
        default=None,
        help="folder of the sets and their SHA256SUMS (default: the committed ones)",
    )
    s.set_defaults(fn=run)
