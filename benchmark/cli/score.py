"""``recallgrid score``: a submission on the evaluation sets."""

from __future__ import annotations

import argparse
import json
import re
from typing import Any

from benchmark.cli.console import console
from benchmark.cli.parsing import fail, int_range, out_dir, positive_float
from benchmark.maps.layouts import LAYOUT_NAMES


def episodes_arg(text: str) -> int:
    """An argparse ``type``: a number of maps, 1 to the size of an evaluation set."""
    from benchmark.scoring import EVAL_MAPS  # the scorer is imported only when needed

    return int_range(1, EVAL_MAPS)(text)


def policy_arg(text: str) -> tuple[str, Any]:
    """``key=value``: the value as JSON (numbers, true/false, lists, quoted strings), else as
    the text itself."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(
            f"expected key=value with a Python name as key, got {text!r}"
        )
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def run_name(text: str) -> str:
    """A run name: it becomes file names, so letters, digits and ``. _ + -`` only."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}", text):
        raise argparse.ArgumentTypeError(f"expected letters, digits and . _ + -, got {text!r}")
    return text


def run(args: argparse.Namespace) -> int:
    from benchmark.scoring import Limits, format_table, score

    if args.resume and args.evalset == "fresh":
        return fail("recallgrid score", "--resume: a fresh evaluation set cannot be resumed")
    if args.resume and (args.out is None or args.no_record):
        return fail("recallgrid score", "--resume: needs --out and the recordings (no --no-record)")
    limits = Limits(
        step_timeout=args.step_timeout,
        episode_timeout=args.episode_timeout,
        memory_mb=args.memory_mb,
    )
    doc = score(
        args.policy,
        args.layout,
        out=args.out,
        episodes=args.episodes,
        workers=args.workers,
        limits=limits,
        record=not args.no_record,
        resume=args.resume,
        sandbox=not args.no_sandbox,
        evalset=args.evalset,
        name=args.name,
        policy_args=dict(args.policy_arg or []) or None,
        author=args.author,
        code_url=args.code_url,
        force=args.force,
        executor=args.executor,
    )
    console.print(format_table(doc))
    if args.out:
        console.print(f"results in {args.out}/summary.json and {args.out}/episodes.parquet")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("score", help="score a policy on the evaluation sets")
    s.add_argument(
        "policy", help="built-in name, module:factory, file.py:factory or checkpoint dir"
    )
    s.add_argument(
        "--layout",
        default="all",
        choices=[*LAYOUT_NAMES, "all"],
        help="layout to score on, or 'all' (default: all)",
    )
    s.add_argument(
        "--out", type=out_dir, default=None, help="folder for summary, episodes, recordings"
    )
    s.add_argument(
        "--episodes",
        type=episodes_arg,
        default=None,
        help="first N maps of each set, 1 to the set's size (default: all)",
    )
    s.add_argument(
        "--workers", type=int_range(1), default=None, help="worker processes (default: CPUs)"
    )
    s.add_argument(
        "--executor",
        choices=["local", "ray"],
        default=None,
        help="where map-by-map policies play: local processes or Ray tasks (at $RAY_ADDRESS, "
        "else a Ray started here) (default: $RECALLGRID_EXECUTOR, else local)",
    )
    s.add_argument(
        "--step-timeout", type=positive_float, default=5.0, help="seconds per action (> 0)"
    )
    s.add_argument(
        "--episode-timeout",
        type=positive_float,
        default=120.0,
        help="seconds per episode (> 0)",
    )
    s.add_argument(
        "--memory-mb", type=int_range(1), default=4096, help="policy process memory limit in MB"
    )
    s.add_argument("--no-record", action="store_true", help="write no MCAP/Rerun recordings")
    s.add_argument(
        "--evalset",
        default="public",
        choices=["public", "fresh"],
        help="public: the committed -v0 sets; fresh: maps drawn now from a secret, committed to "
        "in OUT/commitment.json before the first episode and revealed in summary.json after the "
        "last (check with `recallgrid verify OUT`)",
    )
    s.add_argument(
        "--name",
        type=run_name,
        default=None,
        help="the run's name, for its files and leaderboard row (default: from the submission)",
    )
    s.add_argument(
        "--policy-arg",
        type=policy_arg,
        action="append",
        metavar="KEY=VALUE",
        help="a keyword argument for the submission's factory (repeatable; VALUE as JSON or text)",
    )
    s.add_argument("--author", default=None, help="who submits it, recorded in summary.json")
    s.add_argument(
        "--code-url", default=None, help="where its code is published, recorded in summary.json"
    )
    s.add_argument(
        "--force",
        action="store_true",
        help="overwrite a finished run in --out (without it, such a folder is refused)",
    )
    s.add_argument(
        "--no-sandbox",
        action="store_true",
        help="run the policy without the kernel sandbox: trusted local code only (the summary "
        "says so); needed where user namespaces, Landlock or seccomp are unavailable",
    )
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run in --out from its recordings (plays only the missing maps)",
    )
    s.set_defaults(fn=run)
