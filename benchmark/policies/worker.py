"""The policy process: enter the sandbox, load the submission, answer the scorer's frames.

Started by the scorer as ``python -m benchmark.policies.worker CONFIG`` with one socket as its
only inherited descriptor (``CONFIG`` is JSON: the socket's fd, the submission, the layout, the
sandbox's paths and limits). Every frame in and out is :mod:`benchmark.policies.wire`'s; nothing
is pickled. The submission's code runs only after every layer of :mod:`benchmark.policies.jail`
is in force; this module imports the policy side of the package only, never the scorer.
"""

from __future__ import annotations

import json
import operator
import os
import socket
import sys
import traceback
from typing import Any

from benchmark.policies import wire


def _recv_request(sock: socket.socket) -> tuple[int, bytes]:
    """One scorer frame: (kind, payload). The scorer sends a frame only after the reply to the
    one before, so one ``recv`` usually holds all of it."""
    buf, need = bytearray(), wire.REQUEST.size
    while True:
        chunk = sock.recv(max(need - len(buf), 1 << 16))
        if not chunk:
            raise EOFError
        buf += chunk
        if len(buf) >= wire.REQUEST.size:
            kind, n = wire.REQUEST.unpack_from(buf)
            need = wire.REQUEST.size + n
            if len(buf) >= need:
                return kind, bytes(buf[wire.REQUEST.size : need])


def _act_reply(policy: Any, observation: dict, subgoals: bool, check_action: Any) -> bytes:
    raw = policy.act(observation)
    try:
        action = check_action(raw)
    except ValueError as e:
        return wire.reply(wire.INVALID, text=str(e)[:300])
    goal = -2
    if subgoals:
        g = policy.subgoal()
        try:
            goal = operator.index(g)
            if not -(2**63) <= goal < 2**63:
                raise OverflowError
        except (TypeError, OverflowError):
            return wire.reply(
                wire.INVALID, text=f"invalid subgoal {repr(g)[:100]} of type {type(g).__name__}"
            )
    return wire.reply(wire.ACTION, action, goal)


def _batch_reply(policy: Any, observations: dict, subgoals: bool) -> bytes:
    import numpy as np

    n = len(observations["position"])
    raw = np.asarray(policy.act_batch(observations))
    if raw.shape != (n,) or raw.dtype.kind not in "iu":
        return wire.reply(
            wire.INVALID, text=f"act_batch returned {raw.dtype} {raw.shape}, expected ({n},) ints"
        )
    goals = np.full(n, -2, np.int64)
    if subgoals:
        g = np.asarray(policy.subgoal_batch())
        if g.shape != (n,) or g.dtype.kind not in "iu":
            return wire.reply(
                wire.INVALID, text=f"subgoal_batch returned {g.dtype} {g.shape}, expected ({n},)"
            )
        goals = g
    return wire.actions_reply(np.clip(raw, -1, 2**31), np.clip(goals, -(2**31), 2**31))


def serve(sock: socket.socket, spec: str, layout_name: str, args: dict | None = None) -> None:
    """Load the submission for ``layout_name`` and answer frames until CLOSE or EOF."""
    from benchmark.core.interface import check_action, record_dtype
    from benchmark.maps.layouts import load_layout
    from benchmark.policies.protocol import has_subgoals
    from benchmark.policies.submission import SubmissionError, load_policy

    def load(name: str) -> tuple[Any, Any, dict, bool, bool] | None:
        try:
            layout = load_layout(name)
            policy = load_policy(spec, layout, args)
        except SubmissionError as e:
            sock.sendall(wire.reply(wire.LOAD_ERROR, text=str(e)))
            return None
        except BaseException as e:
            sock.sendall(wire.reply(wire.LOAD_ERROR, text=f"submission {spec!r}: {e!r}"))
            return None
        batched = callable(getattr(policy, "act_batch", None))
        subgoals = (
            callable(getattr(policy, "subgoal_batch", None)) if batched else has_subgoals(policy)
        )
        flags = (
            (wire.READY_SUBGOALS if subgoals else 0)
            | (wire.READY_PRIVILEGED if getattr(policy, "privileged", False) else 0)
            | (wire.READY_BATCHED if batched else 0)
        )
        sock.sendall(wire.reply(wire.READY, flags))
        info = {"layout": layout.name, "horizon": layout.horizon, "goal_score": layout.goal_score}
        return policy, record_dtype(layout), info, subgoals, has_subgoals(policy)

    loaded = load(layout_name)
    while loaded is not None:
        policy, dtype, info, subgoals, act_subgoals = loaded
        try:
            kind, payload = _recv_request(sock)
        except (EOFError, OSError):
            return
        if kind == wire.CLOSE:
            return
        if kind == wire.LOAD:
            loaded = load(payload.decode())
            continue
        try:
            if kind in (wire.RESET_BATCH, wire.ACT_BATCH):
                batch = wire.decode_batch(payload, dtype)
                if kind == wire.RESET_BATCH:
                    reset_batch = getattr(policy, "reset_batch", None)
                    if callable(reset_batch):
                        reset_batch(batch, dict(info))
                    out = wire.reply(wire.DONE)
                else:
                    out = _batch_reply(policy, batch, subgoals)
                sock.sendall(out)
                continue
            obs = wire.decode_observation(payload, dtype)
            if kind == wire.RESET:
                reset = getattr(policy, "reset", None)
                if callable(reset):
                    reset(obs, dict(info))
                out = wire.reply(wire.DONE)
            else:
                out = _act_reply(policy, obs, act_subgoals, check_action)
        except MemoryError:
            out = wire.reply(wire.ERROR, text="MemoryError (the policy's memory limit)")
        except BaseException:
            out = wire.reply(wire.ERROR, text=traceback.format_exc(limit=-8))
        sock.sendall(out)


def main(argv: list[str]) -> int:
    """The policy process's entry point."""
    cfg = json.loads(argv[0])
    sock = socket.socket(fileno=cfg["fd"])
    sandbox_info: dict = {"sandbox": False, "layers": ["a process of its own (no sandbox)"]}
    if cfg["sandbox"]:
        from benchmark.policies.jail import JailError, JailSpec, enter

        try:
            sandbox_info = enter(JailSpec(**cfg["jail"]))
        except JailError as e:
            sock.sendall(wire.reply(wire.LOAD_ERROR, text=f"sandbox: {e}"))
            return 3
    else:
        from benchmark.policies.jail import die_with_parent

        die_with_parent()
        if os.getppid() != cfg["parent"]:  # the scorer's worker ended before that
            return 1
        if cfg["jail"]["memory_mb"] > 0:
            import resource

            limit = cfg["jail"]["memory_mb"] * 1024 * 1024
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    # Reported before any of the submission's code runs, so the scorer can trust it.
    sock.sendall(wire.reply(wire.JAILED, text=json.dumps(sandbox_info)))
    for path in reversed(cfg.get("sys_path", [])):
        sys.path.insert(0, path)
    os.chdir(cfg.get("cwd") or "/")
    serve(sock, cfg["spec"], cfg["layout"], cfg.get("args"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
