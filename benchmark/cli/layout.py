"""``recallgrid layout``: validate a layout file and print it canonically."""

from __future__ import annotations

import argparse
import sys

from benchmark.cli.console import console


def run(args: argparse.Namespace) -> int:
    from benchmark.maps.layouts import LayoutError, load_layout

    try:
        layout = load_layout(args.layout)
    except (LayoutError, FileNotFoundError) as e:
        console.print(f"[red]{e}[/red]")
        return 1
    sys.stdout.write(str(layout))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("layout", help="validate a layout file and print it canonically")
    s.add_argument("layout", help="built-in name or path")
    s.set_defaults(fn=run)
