"""A submitted policy in its own process: it gets observation copies and returns actions.

The environment, the map and the hidden values stay in the scorer's process. Inside the policy's
process an audit hook refuses to import the scorer's modules or open the evaluation sets, and a
memory limit applies. A policy that raises, hangs, dies or runs out of memory surfaces here as
:class:`PolicyFailure` with a status (``error`` or ``timeout``) and a message.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.policies.worker import policy_main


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


class PolicyProcess:
    """A running submission. ``act`` returns the policy's raw action and its subgoal."""

    def __init__(self, spec: str, layout_source: str, limits: Limits, blocked_dir: Path) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.limits = limits
        self._proc = ctx.Process(
            target=policy_main,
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
