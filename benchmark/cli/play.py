"""``recallgrid play``: a policy on seeded maps, printed (a quick look, no scoring)."""

from __future__ import annotations

import argparse

from benchmark.cli.console import console
from benchmark.cli.parsing import int_range
from benchmark.maps.layouts import BUILTIN_LAYOUTS


def run(args: argparse.Namespace) -> int:
    """Play a policy on seeded maps and print the episodes (a quick look, no scoring)."""
    from benchmark.envs.env import RecallGridEnv
    from benchmark.policies.submission import load_policy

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


def add_parser(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("play", help="play a policy on seeded maps and print the episodes")
    s.add_argument(
        "policy",
        nargs="?",
        default="greedy",
        help="built-in name, module:factory, file.py:factory or checkpoint dir (default: greedy)",
    )
    s.add_argument(
        "--layout",
        default="maze",
        choices=BUILTIN_LAYOUTS,
        help="layout to play on (default: maze)",
    )
    s.add_argument(
        "--seed", type=int_range(0), default=0, help="seed of the first map, >= 0 (default: 0)"
    )
    s.add_argument(
        "--episodes",
        type=int_range(1, 1000),
        default=2,
        help="maps to play, seeds S, S+1, ... (1-1000, default: 2)",
    )
    s.set_defaults(fn=run)
