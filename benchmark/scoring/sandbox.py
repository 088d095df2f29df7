"""A submitted policy in its own sandboxed process, spoken to in fixed binary frames.

The environment, the map and the hidden values stay in the scorer's process. The policy's
process (:mod:`benchmark.policies.worker`) is started with a minimal environment, its own
session, no descriptor but one socket, and enters the kernel's isolation layers
(:mod:`benchmark.policies.jail`) before the submission loads. Every reply is read without
blocking against the deadline and validated before use (:mod:`benchmark.policies.wire`); nothing
it sends is unpickled. A policy that raises, hangs, half-replies, dies or runs out of memory
surfaces here as :class:`PolicyFailure` with a status (``error``, ``timeout`` or ``invalid``)
and a short message. ``close()`` kills the whole tree: the PID namespace dies with its init.
"""

from __future__ import annotations

import contextlib
import importlib.resources
import importlib.util
import json
import os
import re
import select
import signal
import site
import socket
import stat
import subprocess
import sys
import sysconfig
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import NUM_ACTIONS, SUBGOAL_NONE
from benchmark.policies import wire

STATUSES = ("error", "timeout", "invalid")


@dataclass(frozen=True)
class Limits:
    """Per-step and per-episode time limits (seconds), and the policy's memory limit (MiB)."""

    step_timeout: float = 5.0
    episode_timeout: float = 120.0
    load_timeout: float = 120.0
    memory_mb: int = 4096


class PolicyFailure(RuntimeError):
    """The policy failed; ``status`` is ``error``, ``timeout`` or ``invalid``."""

    def __init__(self, status: str, message: str) -> None:
        self.status = status
        super().__init__(message)

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:  # survives a process pool's pickling
        return (type(self), (self.status, str(self)))


_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def printable(text: str) -> str:
    """A policy's text with its control characters (but newline and tab) written as ``\\xNN``:
    what it says reaches terminals and files, never as escape sequences."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


class SandboxUnavailable(RuntimeError):
    """The sandbox cannot be set up here; the message says which layer and why."""


def _package_dir(name: str) -> Path | None:
    # A top-level name is located without running any of its code (its finders only).
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin:
        return None
    origin = Path(spec.origin)
    return origin.parent if origin.name == "__init__.py" else origin


def _shared_folder(folder: str) -> bool:
    """Whether others write into ``folder`` (world-writable or sticky, like ``/tmp`` and
    ``/var/tmp``), or it is ``/`` or a home folder: what else is in it would be readable."""
    if folder in ("/", "/home", os.path.expanduser("~")) or Path(folder).parent == Path("/home"):
        return True
    try:
        mode = os.stat(folder).st_mode
    except OSError:
        return False
    return bool(mode & (stat.S_IWOTH | stat.S_ISVTX))


def readable_by(spec: str, path: str | os.PathLike[str]) -> str | None:
    """The submission's folder that ``path`` lies in (readable by the policy in its sandbox),
    or None."""
    target = Path(path).resolve()
    for folder in submission_paths(absolute_spec(spec))[0]:
        if target.is_relative_to(Path(folder).resolve()):
            return folder
    return None


def submission_paths(spec: str) -> tuple[list[str], list[str]]:
    """(folders the submission needs to read, entries to put on its ``sys.path``), found
    without running any of its code."""
    from benchmark.policies.submission import BUILTINS

    if spec in BUILTINS:
        return [], []
    path = Path(spec)
    if path.is_dir() or path.name == "config.json" or path.suffix == ".safetensors":
        folder = (path if path.is_dir() else path.parent).resolve()
        return [str(folder)], []
    target = spec.rpartition(":")[0]
    if target.endswith(".py"):
        return [str(Path(target).resolve().parent)], []
    where = _package_dir(target.split(".")[0]) if target else None
    if where is None:
        return [], []
    return [str(where)], [str(where.parent)]


def absolute_spec(spec: str) -> str:
    """A path-form submission with its path made absolute (the policy's cwd is ``/``)."""
    from benchmark.policies.submission import BUILTINS

    path = Path(spec)
    if spec not in BUILTINS and path.exists():
        return str(path.resolve())
    target, sep, factory = spec.rpartition(":")
    if sep and target.endswith(".py") and Path(target).exists():
        return f"{Path(target).resolve()}:{factory}"
    return spec


def jail_paths(spec: str) -> dict[str, list[str]]:
    """What the policy may read, and which of the package's folders it must not see."""
    import benchmark

    pkg = Path(benchmark.__file__).resolve().parent
    read = [sys.base_prefix, sys.prefix, *site.getsitepackages(), sysconfig.get_paths()["stdlib"]]
    read += ["/usr", "/lib", "/lib64", "/bin", "/etc/ld.so.cache", "/etc/localtime"]
    read += ["/sys/devices/system/cpu", str(pkg)]
    read.append(str(benchmark.shipped_folder("benchmark.layout_files", "layouts").resolve()))
    baselines = _package_dir("baselines")
    if baselines is not None:
        read.append(str(baselines.resolve()))
    folders, _ = submission_paths(spec)
    read += folders
    # The scorer's side of the package and its data: empty inside the sandbox.
    hide = [
        str(pkg / d) for d in ("scoring", "data", "recording", "datasets", "leaderboard", "cli")
    ]
    read = [p for p in dict.fromkeys(read) if os.path.exists(p)]
    # What lives under /tmp (a checkout, a venv, a submission there) stays visible through the
    # sandbox's private /tmp: bound read-only at the same path.
    keep = [p for p in read if os.path.isdir(p) and p.startswith("/tmp/")]
    return {"read": read, "hide": hide, "keep": keep}


_ENV = {
    "PATH": "/usr/bin:/bin",
    "HOME": "/tmp",
    "TMPDIR": "/tmp",
    "LANG": "C.UTF-8",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "NUMBA_CACHE_DIR": "/tmp/numba",
}


class PolicyProcess:
    """A running submission. ``act`` returns its action and subgoal, validated.

    ``sandbox=False`` runs it without the kernel's isolation (trusted local code only; the scorer
    marks such results). ``isolation`` is what the policy's process reported was in force.
    """

    def __init__(
        self,
        spec: str,
        layout_source: str,
        limits: Limits,
        sandbox: bool = True,
        args: dict[str, Any] | None = None,
    ) -> None:
        self.limits = limits
        mine, theirs = socket.socketpair()
        spec = absolute_spec(spec)
        folders, sys_path = submission_paths(spec)
        shared = [f for f in folders if _shared_folder(f)]
        if sandbox and shared:
            raise PolicyFailure(
                "error",
                f"submission {spec!r}: its folder {shared[0]} is readable inside the sandbox, and "
                "that folder is shared with everything else: move the submission into a folder "
                "of its own",
            )
        cfg = {
            "fd": theirs.fileno(),
            "spec": spec,
            "args": args or {},
            "layout": layout_source,
            "sandbox": sandbox,
            "jail": {"memory_mb": limits.memory_mb, **jail_paths(spec)},
            "sys_path": sys_path,
            "cwd": None if sandbox else os.getcwd(),
            "parent": os.getpid(),
        }
        env = dict(_ENV)
        if not sandbox:
            env = {**os.environ, **{k: v for k, v in _ENV.items() if "NUM_THREADS" in k}}
        self._proc = subprocess.Popen(
            [sys.executable, "-E", "-s", "-P", "-m", "benchmark.policies.worker", json.dumps(cfg)],
            pass_fds=(theirs.fileno(),),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            cwd="/",
            start_new_session=True,
        )
        theirs.close()
        mine.setblocking(False)  # for good: every wait is a poll against a deadline
        self._sock = mine
        self._readable, self._writable = select.poll(), select.poll()
        self._readable.register(mine, select.POLLIN)
        self._writable.register(mine, select.POLLOUT)
        # The first frame comes before any of the submission's code runs: what is in force.
        kind, _, _, text = self._call(
            None, limits.load_timeout, "entering the sandbox", wire.JAILED, wire.LOAD_ERROR
        )
        if kind == wire.LOAD_ERROR:
            self.close()
            raise SandboxUnavailable(text)
        self.isolation: dict[str, Any] = json.loads(text)
        self._ready(None, layout_source)

    def _ready(self, msg: bytes | None, layout: str) -> None:
        kind, a, _, text = self._call(
            msg, self.limits.load_timeout, "loading", wire.READY, wire.LOAD_ERROR
        )
        if kind == wire.LOAD_ERROR:
            self.close()
            raise PolicyFailure("error", text)
        self.subgoals = bool(a & wire.READY_SUBGOALS)
        self.batched = bool(a & wire.READY_BATCHED)
        from benchmark.core.interface import record_dtype
        from benchmark.maps.layouts import load_layout

        lay = load_layout(layout)
        self.layout = layout
        self.num_items = lay.board.num_items
        self._dtype = record_dtype(lay)

    def switch(self, layout_source: str) -> None:
        """Load the same submission for another layout, in the same process (no new spawn)."""
        self._ready(wire.request(wire.LOAD, layout_source.encode()), layout_source)

    def _fail(self, status: str, message: str) -> PolicyFailure:
        self.kill()
        return PolicyFailure(status, message)

    def _wait(self, poller: select.poll, deadline: float) -> bool:
        """Whether the socket became ready (for ``poller``'s event) before ``deadline``."""
        left = deadline - time.monotonic()
        return left > 0 and bool(poller.poll(left * 1000.0))

    def _send(self, msg: bytes, deadline: float, what: str) -> None:
        view, sent = memoryview(msg), 0
        while sent < len(msg):
            try:
                sent += self._sock.send(view[sent:])
                continue
            except BlockingIOError:
                pass
            except OSError as e:
                raise self._died(what, e) from None
            if not self._wait(self._writable, deadline):
                raise self._fail("timeout", f"the policy stopped reading ({what})")

    def _read(self, n: int, deadline: float, what: str, timeout: float) -> bytearray:
        buf, got = bytearray(n), 0
        view = memoryview(buf)
        while got < n:
            if not self._wait(self._readable, deadline):
                raise self._fail("timeout", f"the policy took more than {timeout:.3g} s ({what})")
            try:
                k = self._sock.recv_into(view[got:])
            except BlockingIOError:
                continue
            except OSError as e:
                raise self._died(what, e) from None
            if not k:
                raise self._died(what, None)
            got += k
        return buf

    def _died(self, what: str, e: Exception | None) -> PolicyFailure:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._proc.wait(1.0)
        code = self._proc.returncode
        if code is None:
            return self._fail("error", f"the policy closed its socket ({what})")
        return self._fail("error", f"the policy's process died ({what}; exit code {code})")

    def _call(
        self, msg: bytes | None, timeout: float, what: str, *expect: int
    ) -> tuple[int, int, int, str]:
        deadline = time.monotonic() + max(timeout, 0.0)
        if msg is not None:
            self._send(msg, deadline, what)
        head = self._read(wire.REPLY.size, deadline, what, timeout)
        kind, n, a, b = wire.REPLY.unpack(head)
        if kind == wire.ACTIONS and wire.ACTIONS in expect:
            if n != 16 * a or not 0 < a <= wire.MAX_BATCH:
                raise self._fail("error", f"protocol: an actions frame of {n} bytes for {a}")
            self._body = self._read(n, deadline, what, timeout)
            return kind, a, b, ""
        if n > wire.MAX_TEXT:  # checked before a byte of it is read
            raise self._fail("error", f"protocol: a reply of {n} bytes of text ({what})")
        text = printable(self._read(n, deadline, what, timeout).decode("utf-8", "replace"))
        if kind in (wire.ERROR, wire.INVALID, wire.LOAD_ERROR):
            if kind == wire.LOAD_ERROR and wire.LOAD_ERROR in expect:
                return kind, a, b, text
            status = "invalid" if kind == wire.INVALID else "error"
            raise PolicyFailure(status, f"{what}: {text}" if kind != wire.ERROR else text)
        if kind not in expect:
            raise self._fail("error", f"protocol: reply of kind {kind} to {what}")
        return kind, a, b, text

    def _ask(self, data: bytes, timeout: float, what: str, expect: int) -> tuple[int, int]:
        """One request and its reply's two int64 fields; an exception the policy raised comes
        back as ``error`` with the method's name."""
        try:
            _, a, b, _ = self._call(data, timeout, what, expect)
        except PolicyFailure as e:
            if e.status == "error" and not str(e).startswith(("the policy", "protocol")):
                raise PolicyFailure("error", f"{what} raised:\n{e}") from None
            raise
        return a, b

    def reset(self, observation: dict, timeout: float) -> None:
        """Start an episode with its first observation."""
        data = wire.encode_observation(observation, self._dtype)
        self._ask(wire.request(wire.RESET, data), timeout, "reset", wire.DONE)

    def act(self, observation: dict, timeout: float) -> tuple[int, int]:
        """The policy's action (0-4) and subgoal for one observation, validated."""
        data = wire.request(wire.ACT, wire.encode_observation(observation, self._dtype))
        a, b = self._ask(data, timeout, "act", wire.ACTION)
        if not 0 <= a < NUM_ACTIONS:
            raise PolicyFailure("invalid", f"invalid action {a}: expected 0-{NUM_ACTIONS - 1}")
        if not (b in (SUBGOAL_NONE, -1) or 0 <= b < self.num_items):
            raise PolicyFailure(
                "invalid", f"invalid subgoal {b}: expected -2, -1 or an item 0-{self.num_items - 1}"
            )
        return a, b

    def reset_batch(self, observations: dict, timeout: float) -> None:
        """Start ``B`` episodes of a lockstep run with their first observations."""
        data = wire.request(wire.RESET_BATCH, wire.encode_batch(observations, self._dtype))
        self._ask(data, timeout, "reset_batch", wire.DONE)

    def act_batch(self, observations: dict, timeout: float) -> tuple[np.ndarray, np.ndarray]:
        """The policy's (B,) actions and subgoals for a batch; rows outside the valid ranges
        are left for the caller to reject (:func:`invalid_rows`)."""
        data = wire.request(wire.ACT_BATCH, wire.encode_batch(observations, self._dtype))
        b, _ = self._ask(data, timeout, "act_batch", wire.ACTIONS)
        values = np.frombuffer(self._body, "<i8")
        n = len(observations["position"])
        if b != n:
            raise self._fail("error", f"protocol: {b} actions for a batch of {n}")
        return values[:n].astype(np.int64), values[n:].astype(np.int64)

    def invalid_rows(self, actions: np.ndarray, subgoals: np.ndarray) -> np.ndarray:
        """(B,) bool: rows whose action or subgoal is out of range."""
        bad_goal = ~((subgoals == SUBGOAL_NONE) | (subgoals == -1))
        bad_goal &= ~((subgoals >= 0) & (subgoals < self.num_items))
        return (actions < 0) | (actions >= NUM_ACTIONS) | bad_goal

    def pause(self) -> None:
        """Stop the policy's processes (SIGSTOP, which it cannot catch) while its worker waits
        for work: a policy kept between episodes burns no CPU meanwhile (another submission's
        run included)."""
        with contextlib.suppress(ProcessLookupError, PermissionError, ChildProcessError):
            os.killpg(self._proc.pid, signal.SIGSTOP)
            # Until it has stopped (or ended): its status stays for Popen to collect.
            os.waitid(os.P_PID, self._proc.pid, os.WSTOPPED | os.WEXITED | os.WNOWAIT)

    def resume(self) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self._proc.pid, signal.SIGCONT)

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def kill(self) -> None:
        """Kill the policy's whole process group (its PID namespace dies with its init)."""
        if self._proc.poll() is None:
            # The jailed init (the waiter's child, PID 1 of the policy's namespace) first: its
            # tree dies with it, whatever process group it is in.
            children = Path(f"/proc/{self._proc.pid}/task/{self._proc.pid}/children")
            with contextlib.suppress(OSError):
                for pid in children.read_text().split():
                    with contextlib.suppress(ProcessLookupError, PermissionError):
                        os.kill(int(pid), signal.SIGKILL)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self._proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._proc.wait(5.0)

    def close(self) -> None:
        """End the policy's process: killed at once (it keeps nothing that needs saving; a
        graceful exit would cost its interpreter's teardown, a fifth of a second)."""
        self.kill()
        self._sock.close()
