"""``recallgrid layout``: validate a layout file and print it canonically."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchmark.cli.parsing import fail, suggest
from benchmark.maps.layouts import BUILTIN_LAYOUTS, builtin_key


def run(args: argparse.Namespace) -> int:
    from benchmark.maps.layouts import load_layout

    key = builtin_key(args.layout)
    path = Path(args.layout)
    if key is None and not path.exists():
        return fail(
            "recallgrid layout",
            f"argument layout: no layout named {args.layout!r} and no such file"
            f"{suggest(args.layout.lower(), BUILTIN_LAYOUTS)} (expected one of "
            f"{', '.join(BUILTIN_LAYOUTS)} or a path to a layout file)",
        )
    if key is None and path.is_dir():
        return fail("recallgrid layout", f"argument layout: expected a file, got the folder {path}")
    try:
        layout = load_layout(args.layout)  # a LayoutError names the file, line and column
    except UnicodeDecodeError:
        return fail("recallgrid layout", f"argument layout: {path}: not a text file (UTF-8)")
    sys.stdout.write(str(layout))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("layout", help="validate a layout file and print it canonically")
    s.add_argument(
        "layout", help=f"built-in name ({', '.join(BUILTIN_LAYOUTS)}) or path to a layout file"
    )
    s.set_defaults(fn=run)
