"""A submitted policy in its own process: it gets observation copies and returns actions.

The environment, the map and the hidden values stay in the scorer's process. Inside the policy's
process an audit hook refuses to import the scorer's modules or open the evaluation sets, and a
memory limit applies. A policy that raises, hangs, dies or runs out of memory surfaces here as
:class:`PolicyFailure` with a status (``error`` or ``timeout``) and a message.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

BLOCKED_MODULES = ("benchmark.evalsets", "benchmark.scoring")


@dataclass(frozen=True)
class Limits:
    """Per-step and per-episode time limits (seconds), and the policy's memory limit (MiB)."""

    step_timeout: float = 5.0
    episode_timeout: float = 120.0
    load_timeout: float = 120.0
    memory_mb: int = 4096


class PolicyFailure(RuntimeError):
    """The policy failed; ``status`` is ``error`` or ``timeout``."""

    def __init__(self, status: str, message: str) -> None:
        self.status = status
        super().__init__(message)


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


def _worker(conn: Any, spec: str, layout_source: str, memory_mb: int, blocked_dir: str) -> None:
    if memory_mb > 0:
        import resource

        limit = memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    _install_guard(blocked_dir)
    from benchmark.layouts import load_layout
    from benchmark.policy import has_subgoals
    from benchmark.submission import SubmissionError, load_policy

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


class PolicyProcess:
    """A running submission. ``act`` returns the policy's raw action and its subgoal."""

    def __init__(self, spec: str, layout_source: str, limits: Limits, blocked_dir: Path) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.limits = limits
        self._proc = ctx.Process(
            target=_worker,
            args=(child, spec, layout_source, limits.memory_mb, str(blocked_dir)),
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._ready(None)

    def _ready(self, msg: tuple | None) -> None:
        kind, payload = self._call(msg, self.limits.load_timeout, "loading")
        if kind == "load_error":
            self.close()
            raise PolicyFailure("error", payload)
        self.subgoals: bool = payload["subgoals"]

    def switch(self, layout_source: str) -> None:
        """Load the same submission for another layout, in the same process (no new spawn)."""
        self._ready(("load", layout_source))

    def _call(self, msg: tuple | None, timeout: float, what: str) -> tuple:
        try:
            if msg is not None:
                self._conn.send(msg)
            if not self._conn.poll(max(timeout, 0.0)):
                self.kill()
                raise PolicyFailure(
                    "timeout", f"the policy took more than {timeout:.3g} s ({what})"
                )
            return self._conn.recv()
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError) as e:
            self._proc.join(1.0)
            code = self._proc.exitcode
            self.kill()
            raise PolicyFailure(
                "error", f"the policy's process died ({what}; exit code {code}): {e!r}"
            ) from None

    def reset(self, observation: dict, info: dict, timeout: float) -> None:
        reply = self._call(("reset", observation, info), timeout, "reset")
        if reply[0] == "error":
            raise PolicyFailure("error", f"reset raised:\n{reply[1]}")

    def act(self, observation: dict, timeout: float) -> tuple[Any, int | None]:
        reply = self._call(("act", observation), timeout, "act")
        if reply[0] == "error":
            raise PolicyFailure("error", f"act raised:\n{reply[1]}")
        return reply[1], reply[2]

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()

    def kill(self) -> None:
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(5.0)

    def close(self) -> None:
        if self._proc.is_alive():
            with contextlib.suppress(OSError):
                self._conn.send(("close",))
            self._proc.join(2.0)
        self.kill()
        self._conn.close()
