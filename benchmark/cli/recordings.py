"""``recallgrid inspect|view|rescore``: look into a recording, view it, re-score it."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from benchmark.cli.parsing import (
    Parser,
    fail,
    int_range,
    new_file,
    non_negative_float,
    recording_file,
    run_reporting,
)
from benchmark.recording import read_layout, read_mcap
from benchmark.recording.inspect import (
    GRPC_PORT,
    WEB_PORT,
    draw_png,
    episode_table,
    mcap_path,
    replay,
    view,
)
from benchmark.recording.reader import read_header
from benchmark.scoring.results import rescore

COMMANDS = ("inspect", "view", "rescore")


def _json_ready(x: Any) -> Any:
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_ready(v) for v in x]
    return x


def _parser(command: str) -> argparse.ArgumentParser:
    descriptions = {
        "inspect": "List the episodes of a recording; replay one in the terminal or draw it.",
        "view": "Open a recording in the Rerun viewer (servers bound to 127.0.0.1 only).",
        "rescore": "Recompute the metrics of a recording (JSON on stdout).",
    }
    parser = Parser(prog=f"recallgrid {command}", description=descriptions[command])
    parser.add_argument(
        "file", type=recording_file, help="a run's .mcap or .rrd (also .part files)"
    )
    if command == "inspect":
        parser.add_argument(
            "--episode", type=int_range(0), help="replay this episode (0-based) in the terminal"
        )
        parser.add_argument(
            "--png", type=new_file, help="draw the episode's trajectory to this PNG"
        )
        parser.add_argument(
            "--delay",
            type=non_negative_float,
            default=0.1,
            help="seconds between frames, >= 0 (default: 0.1)",
        )
        parser.add_argument("--no-replay", action="store_true", help="with --png: only draw")
    if command == "view":
        mode = parser.add_mutually_exclusive_group()
        mode.add_argument(
            "--web",
            action="store_const",
            const=True,
            dest="web",
            help="serve Rerun's web viewer on 127.0.0.1 (no display needed; the default "
            "where there is no display)",
        )
        mode.add_argument(
            "--native", action="store_const", const=False, dest="web", help="open a window"
        )
        parser.add_argument(
            "--web-port",
            type=int_range(0, 65535),
            default=WEB_PORT,
            help=f"with --web: the web viewer's HTTP port (default: {WEB_PORT}; 0: any free)",
        )
        parser.add_argument(
            "--grpc-port",
            type=int_range(0, 65535),
            default=GRPC_PORT,
            help=f"the viewer's gRPC port (default: {GRPC_PORT}; 0: any free)",
        )
    return parser


def _run(command: str, args: argparse.Namespace) -> int:
    prog = f"recallgrid {command}"
    path = mcap_path(args.file)
    if command == "view":
        if args.file.name.endswith((".mcap", ".mcap.part")):
            try:
                read_header(args.file)
            except ValueError as e:
                return fail(prog, f"argument file: {e}")
        return view(args.file, args.web, args.web_port, args.grpc_port)
    if not path.exists():
        return fail(prog, f"argument file: {args.file} has no .mcap beside it ({path})")
    try:
        read_header(path)  # a ValueError if it is not a RecallGrid recording
        if command == "rescore":
            print(json.dumps(_json_ready(rescore(path)), indent=2, sort_keys=True))
            return 0
        run_meta, episodes, truncated = read_mcap(path)
    except ValueError as e:  # not a RecallGrid recording
        return fail(prog, f"argument file: {e}")

    from rich.console import Console

    console = Console() if sys.stdout.isatty() else Console(width=200)  # no cut columns in pipes
    if args.episode is None and args.png is None:
        console.print(episode_table(episodes, title=f"{path.name}: {json.dumps(run_meta)}"))
        if truncated:
            console.print(f"[yellow]{path}: truncated; {len(episodes)} complete episodes[/]")
        return 0
    k = 0 if args.episode is None else args.episode
    if not 0 <= k < len(episodes):
        return fail(
            prog, f"argument --episode: no episode {k} ({len(episodes)} complete in {path})"
        )
    layout = read_layout(path)
    if args.png is not None:
        draw_png(layout, episodes[k], args.png)
        print(f"wrote {args.png}")
        if args.episode is None or args.no_replay:
            return 0
    replay(layout, episodes[k], delay=args.delay)
    return 0


def main(command: str, argv: list[str]) -> int:
    """``recallgrid inspect|view|rescore``; returns the exit code."""
    if command not in COMMANDS:
        raise ValueError(f"unknown command {command!r}: expected inspect, view or rescore")
    args = _parser(command).parse_args(argv)
    return run_reporting(f"recallgrid {command}", lambda: _run(command, args))
