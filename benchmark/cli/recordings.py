"""``recallgrid inspect|view|rescore``: look into a recording, view it, re-score it."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from benchmark.recording import read_layout, read_mcap
from benchmark.recording.inspect import draw_png, episode_table, mcap_path, replay, view
from benchmark.scoring.results import rescore


def _json_ready(x: Any) -> Any:
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_ready(v) for v in x]
    return x


def main(command: str, argv: list[str]) -> int:
    """``recallgrid inspect|view|rescore``."""
    parser = argparse.ArgumentParser(prog=f"recallgrid {command}")
    parser.add_argument("file", type=Path, help="a run's .mcap or .rrd (also .part files)")
    if command == "inspect":
        parser.add_argument("--episode", type=int, help="replay this episode in the terminal")
        parser.add_argument("--png", type=Path, help="draw the episode's trajectory to this PNG")
        parser.add_argument("--delay", type=float, default=0.1, help="seconds between frames")
        parser.add_argument("--no-replay", action="store_true", help="with --png: only draw")
    elif command not in ("view", "rescore"):
        raise ValueError(f"unknown command {command!r}: expected inspect, view or rescore")
    args = parser.parse_args(argv)
    if not args.file.exists():
        print(f"recallgrid {command}: no such file: {args.file}", file=sys.stderr)
        return 2
    if command == "view":
        return view(args.file)
    path = mcap_path(args.file)
    if command == "rescore":
        print(json.dumps(_json_ready(rescore(path)), indent=2, sort_keys=True))
        return 0

    from rich.console import Console

    run_meta, episodes, truncated = read_mcap(path)
    console = Console() if sys.stdout.isatty() else Console(width=200)  # no cut columns in pipes
    if args.episode is None and args.png is None:
        console.print(episode_table(episodes, title=f"{path.name}: {json.dumps(run_meta)}"))
        if truncated:
            console.print(f"[yellow]{path}: truncated; {len(episodes)} complete episodes[/]")
        return 0
    k = 0 if args.episode is None else args.episode
    if not 0 <= k < len(episodes):
        print(f"recallgrid inspect: no episode {k} ({len(episodes)} in {path})", file=sys.stderr)
        return 2
    layout = read_layout(path)
    if args.png is not None:
        draw_png(layout, episodes[k], args.png)
        print(f"wrote {args.png}")
        if args.episode is None or args.no_replay:
            return 0
    replay(layout, episodes[k], delay=args.delay)
    return 0
