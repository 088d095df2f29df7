"""The policy process's main loop: load the submission, then answer the scorer's messages.

This module runs inside the policy's own process, so it imports only the policy side of the
package (:mod:`benchmark.policies`, the layouts), never the scorer's modules or data.
"""

from __future__ import annotations

import os
import sys
import traceback
from typing import Any

BLOCKED_MODULES = ("benchmark.scoring", "benchmark.scoring.evalsets")


def _install_guard(blocked_dir: str) -> None:
    blocked = os.path.realpath(blocked_dir)

    def hook(event: str, args: tuple[Any, ...]) -> None:
        if event == "import" and args and args[0] in BLOCKED_MODULES:
            raise ImportError(f"{args[0]} is not available to policies")
        if event == "open" and args and isinstance(args[0], str | bytes | os.PathLike):
            path = os.fsdecode(args[0])
            if os.path.realpath(path).startswith(blocked):
                raise PermissionError(f"{path}: evaluation data is not available to policies")

    sys.addaudithook(hook)


def policy_main(conn: Any, spec: str, layout_source: str, memory_mb: int, blocked_dir: str) -> None:
    if memory_mb > 0:
        import resource

        limit = memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    _install_guard(blocked_dir)
    from benchmark.maps.layouts import load_layout
    from benchmark.policies.protocol import has_subgoals
    from benchmark.policies.submission import SubmissionError, load_policy

    def load(layout: str) -> Any:
        """The policy for ``layout``, reported to the scorer ("ready"), or None ("load_error")."""
        try:
            policy = load_policy(spec, load_layout(layout))
        except SubmissionError as e:
            conn.send(("load_error", str(e)))
            return None
        except BaseException as e:
            conn.send(("load_error", f"submission {spec!r}: loading failed: {e!r}"))
            return None
        info = {
            "subgoals": has_subgoals(policy),
            "privileged": bool(getattr(policy, "privileged", False)),
        }
        conn.send(("ready", info))
        return policy

    policy = load(layout_source)
    if policy is None:
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        kind = msg[0]
        if kind == "close":
            return
        if kind == "load":  # the same submission for another layout, in this process
            policy = load(msg[1])
            if policy is None:
                return
            continue
        subgoals = has_subgoals(policy)
        reset = getattr(policy, "reset", None)
        try:
            if kind == "reset":
                if callable(reset):
                    reset(msg[1], msg[2])
                conn.send(("ok", None))
            else:
                action = policy.act(msg[1])
                goal = policy.subgoal() if subgoals else None
                try:
                    conn.send(("act", action, goal))
                except Exception:
                    conn.send(("act", f"<unpicklable {type(action).__name__}>", goal))
        except MemoryError:
            conn.send(("error", f"MemoryError (limit {memory_mb} MiB)"))
        except BaseException:
            conn.send(("error", traceback.format_exc(limit=-8)))
