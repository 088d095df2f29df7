"""The ``recallgrid`` command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console

from benchmark.layouts import LAYOUT_NAMES

console = Console()


def _score(args: argparse.Namespace) -> int:
    from benchmark.sandbox import Limits, PolicyFailure
    from benchmark.scoring import ResumeError, format_table, score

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


def _play(args: argparse.Namespace) -> int:
    """Play a policy on seeded maps and print the episodes (a quick look, no scoring)."""
    from benchmark.env import RecallGridEnv
    from benchmark.submission import load_policy

    env = RecallGridEnv(args.layout, render_mode="ansi")
    policy = load_policy(args.policy, env.layout)
    for k in range(args.episodes):
        obs, info = env.reset(seed=args.seed + k)
        if hasattr(policy, "reset"):
            policy.reset(obs, {**info, "episode": k, "map": env._map})
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(policy.act(obs))
            total += r
            done = term or trunc
        console.print(f"[bold]{args.layout} seed {args.seed + k}[/bold]")
        console.print(env.render(), markup=False, highlight=False)
        console.print(
            f"return {total:.2f}, {'success' if term else 'failure'} in {info['steps']} steps"
        )
    return 0


def _leaderboard(args: argparse.Namespace) -> int:
    from benchmark.leaderboard import write_leaderboard

    path = write_leaderboard(Path(args.scores), Path(args.output), plots=not args.no_plots)
    console.print(f"wrote {path}")
    return 0


def _evalsets(args: argparse.Namespace) -> int:
    from benchmark.evalsets import EvalSetError, data_dir, load_evalset, write_evalsets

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


def _layouts(args: argparse.Namespace) -> int:
    from benchmark.layouts import LayoutError, load_layout

    try:
        layout = load_layout(args.layout)
    except (LayoutError, FileNotFoundError) as e:
        console.print(f"[red]{e}[/red]")
        return 1
    sys.stdout.write(str(layout))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="recallgrid", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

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
    s.set_defaults(fn=_score)

    s = sub.add_parser("play", help="play a policy on seeded maps and print the episodes")
    s.add_argument("policy", nargs="?", default="greedy")
    s.add_argument("--layout", default="maze", choices=LAYOUT_NAMES)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--episodes", type=int, default=2)
    s.set_defaults(fn=_play)

    s = sub.add_parser("leaderboard", help="regenerate LEADERBOARD.md from committed score files")
    s.add_argument("--scores", default="leaderboard/scores")
    s.add_argument("--output", default="LEADERBOARD.md")
    s.add_argument("--no-plots", action="store_true")
    s.set_defaults(fn=_leaderboard)

    s = sub.add_parser("evalsets", help="verify (default) or rebuild the evaluation sets")
    s.add_argument("action", nargs="?", default="verify", choices=["verify", "build"])
    s.add_argument("--dir", default=None)
    s.set_defaults(fn=_evalsets)

    s = sub.add_parser("layout", help="validate a layout file and print it canonically")
    s.add_argument("layout", help="built-in name or path")
    s.set_defaults(fn=_layouts)

    for name, helptext in (
        ("datasets", "expert datasets: list, build, download, verify, export"),
        ("inspect", "list the episodes of a recording; replay or draw one"),
        ("view", "open a recording in the Rerun viewer"),
        ("rescore", "recompute the metrics of a recording"),
        ("train", "train one of the paper's baselines (needs the baselines extra)"),
    ):
        sub.add_parser(name, help=helptext, add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "datasets":
        from benchmark.datasets import cli_main

        return cli_main(argv[1:])
    if argv and argv[0] in ("inspect", "view", "rescore"):
        from benchmark.inspect import cli_main as inspect_main

        return inspect_main(argv[0], argv[1:])
    if argv and argv[0] == "train":
        try:
            from baselines.train import cli_main as train_main
        except ImportError as e:
            print(f"recallgrid train needs the baselines extra: {e}", file=sys.stderr)
            return 2
        return train_main(argv[1:])
    args = build_parser().parse_args(argv)
    return int(args.fn(args))


if __name__ == "__main__":
    raise SystemExit(main())
