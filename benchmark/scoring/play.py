"""Playing episodes: one submission on evaluation maps, in a worker of the executor.

Each worker keeps its evaluation set, environment and policy process from one episode to the
next. The environment lives in the worker and the policy in its own process
(:mod:`benchmark.scoring.sandbox`), except the privileged optimal expert, which is handed the map.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.core.interface import check_action
from benchmark.core.observation import observe
from benchmark.core.rules import init_state, step
from benchmark.envs.env import RecallGridEnv
from benchmark.policies.submission import is_privileged, load_policy
from benchmark.recording.episode import EpisodeLog
from benchmark.scoring.evalsets import EvalSet, fresh_evalset, load_evalset
from benchmark.scoring.results import versions
from benchmark.scoring.sandbox import Limits, PolicyFailure, PolicyProcess, SandboxUnavailable


@dataclass(frozen=True)
class Chunk:
    """A unit of work: the maps ``indices`` of one layout, played by one submission."""

    policy: str
    layout: str
    indices: tuple[int, ...]
    limits: Limits
    keep_observations: bool
    sandbox: bool = True
    fresh: tuple[int, int] | None = None  # (secret, maps) of a fresh evaluation set
    args: str = "{}"  # the factory's keyword arguments, as JSON


class _InProcess:
    """A privileged built-in run in the scorer's process (it is handed the map)."""

    isolation = {"sandbox": False, "layers": ["the scorer's process (privileged reference)"]}

    def __init__(self, spec: str, evalset: EvalSet) -> None:
        self.policy = load_policy(spec, evalset.layout)
        self.subgoals = callable(getattr(self.policy, "subgoal", None))
        self.alive = True
        self.map: Any = None

    def reset(self, observation: dict, timeout: float) -> None:
        layout = self.policy.layout
        info = {"layout": layout.name, "horizon": layout.horizon, "goal_score": layout.goal_score}
        self.policy.reset(observation, {**info, "map": self.map})

    def act(self, observation: dict, timeout: float) -> tuple[int, int | None]:
        try:
            a = check_action(self.policy.act(observation))
        except ValueError as e:
            raise PolicyFailure("invalid", str(e)) from None
        return a, (self.policy.subgoal() if self.subgoals else None)

    def close(self) -> None:
        pass


MAX_MESSAGE = 2000  # characters of a failure message kept in the outputs


def _short(text: str) -> str:
    return text if len(text) <= MAX_MESSAGE else text[: MAX_MESSAGE - 20] + " ... (cut)"


def play_episode(
    env: RecallGridEnv, runner: Any, evalset: EvalSet, i: int, chunk: Chunk
) -> EpisodeLog:
    m = evalset.maps[i]
    obs, info = env.reset(options={"map": m})
    log = _new_log(evalset, i, chunk)
    if isinstance(runner, _InProcess):
        runner.map = m  # the privileged reference alone is handed the map
    deadline = time.monotonic() + chunk.limits.episode_timeout
    try:
        runner.reset(obs, min(chunk.limits.step_timeout, chunk.limits.episode_timeout))
        while True:
            budget = min(chunk.limits.step_timeout, deadline - time.monotonic())
            try:
                action, goal = runner.act(obs, budget)
            except PolicyFailure as e:
                if e.status == "invalid":
                    raise PolicyFailure("invalid", f"step {len(log.actions)}: {e}") from None
                raise
            if chunk.keep_observations:
                log.observations.append(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            log.add_step(action, reward, goal, info, int(env.state.pos[0]))
            if terminated or truncated:
                log.success = bool(terminated)
                break
    except PolicyFailure as e:
        log.status, log.message = e.status, _short(str(e))
    except Exception as e:  # a privileged in-process policy raising
        log.status, log.message = "error", _short(repr(e))
    if chunk.keep_observations:
        log.observations.append(obs)
    return log


# What a worker process keeps from one episode to the next: the evaluation set and env of the
# layout it last played, and the policy runner of the (policy, layout, limits) it last served.
_WORKER: dict[str, Any] = {}


def _worker_layout(layout: str, fresh: tuple[int, int] | None) -> tuple[EvalSet, RecallGridEnv]:
    if _WORKER.get("layout") != (layout, fresh):
        evalset = load_evalset(layout) if fresh is None else fresh_evalset(layout, *fresh)
        _WORKER.update(layout=(layout, fresh), evalset=evalset, env=RecallGridEnv(evalset.layout))
    return _WORKER["evalset"], _WORKER["env"]


def _worker_runner(chunk: Chunk, evalset: EvalSet) -> Any:
    key = (chunk.policy, chunk.layout, chunk.limits, chunk.sandbox, chunk.args)
    runner = _WORKER.get("runner")
    old = _WORKER.get("runner_key")
    if isinstance(runner, PolicyProcess):
        runner.resume()  # paused since its last chunk
    if (
        isinstance(runner, PolicyProcess)
        and runner.alive
        and old is not None
        and old != key
        and old[0::2] == key[0::2]  # the same submission and limits, another layout
        and old[3:] == key[3:]
    ):
        runner.switch(chunk.layout)
        _WORKER["runner_key"] = key
    if runner is not None and (_WORKER["runner_key"] != key or not runner.alive):
        close_runners()
        runner = None
    if runner is None:
        _pin_worker()
        if not _WORKER.get("finalizer"):  # close the policy process when this process exits
            import multiprocessing.util

            multiprocessing.util.Finalize(None, close_runners, exitpriority=10)
            _WORKER["finalizer"] = True
        if is_privileged(chunk.policy):
            runner = _InProcess(chunk.policy, evalset)
        else:
            runner = PolicyProcess(
                chunk.policy, chunk.layout, chunk.limits, chunk.sandbox, json.loads(chunk.args)
            )
        _WORKER.update(runner=runner, runner_key=key)
    return runner


def _pin_worker() -> None:
    """In a worker of the local process pool, run on one CPU (the k-th worker on the k-th CPU,
    round the machine), with the policy's process it starts (which inherits it): their round
    trips then stay on one core. A wake-up on another core costs tens of microseconds, more in
    a virtual machine: map by map through one sandboxed process, 6,200 steps/s unpinned against
    21,000-26,000 pinned, measured here."""
    import multiprocessing

    identity = multiprocessing.current_process()._identity  # (k,) in a pool's worker k
    cpus = sorted(os.sched_getaffinity(0))
    if _WORKER.get("pinned") or not identity or len(cpus) < 2:
        return
    os.sched_setaffinity(0, {cpus[(identity[0] - 1) % len(cpus)]})
    _WORKER["pinned"] = True


def close_runners() -> None:
    """Close the policy process this process keeps for the next episode, if any."""
    runner = _WORKER.pop("runner", None)
    _WORKER.pop("runner_key", None)
    if runner is not None:
        runner.close()


def failed_logs(evalset: EvalSet, indices: Sequence[int], chunk: Chunk, e: Exception) -> list:
    """Logs of episodes that could not start: the submission failed to load for this layout,
    or the worker playing them died. Each gets the status and the message."""
    status = e.status if isinstance(e, PolicyFailure) else "error"
    logs = [_new_log(evalset, i, chunk) for i in indices]
    for log in logs:
        log.status, log.message = status, _short(f"the episode could not be played: {e}")
    return logs


def score_chunk(chunk: Chunk) -> list[EpisodeLog]:
    """Play the chunk's maps in this worker (its evaluation set, env and policy kept)."""
    evalset, env = _worker_layout(chunk.layout, chunk.fresh)
    out = []
    runner = None
    for i in chunk.indices:
        try:
            runner = _worker_runner(chunk, evalset)
        except (PolicyFailure, SandboxUnavailable) as e:  # e.g. it loads for one layout only
            out += failed_logs(evalset, [i], chunk, e)
            continue
        out.append(play_episode(env, runner, evalset, i, chunk))
    if isinstance(runner, PolicyProcess):
        runner.pause()  # kept for the next chunk, frozen until then
    return out


def check_submission(
    policy: str,
    layout: str = "maze",
    limits: Limits | None = None,
    sandbox: bool = True,
    args: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Load the submission once in its own process; the isolation it ran under."""
    isolation, runner = open_submission(policy, layout, limits, sandbox, args)
    if runner is not None:
        runner.close()
    return isolation


def open_submission(
    policy: str,
    layout: str = "maze",
    limits: Limits | None = None,
    sandbox: bool = True,
    args: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], PolicyProcess | None]:
    """Load the submission in its own process: (the isolation in force, the running process;
    None for the privileged reference, which plays in the scorer's process).

    Raises ``PolicyFailure`` if it cannot load, ``SandboxUnavailable`` if the sandbox cannot be
    set up here."""
    if is_privileged(policy):
        from benchmark.maps.layouts import load_layout

        load_policy(policy, load_layout(layout), args)
        return dict(_InProcess.isolation), None
    try:
        return_runner = PolicyProcess(policy, layout, limits or Limits(), sandbox, args)
    except SandboxUnavailable as e:
        raise SandboxUnavailable(
            f"the policy's sandbox cannot be set up here ({e}); score trusted local code with "
            "--no-sandbox (sandbox=False), which the summary records"
        ) from None
    return return_runner.isolation, return_runner


def _new_log(evalset: EvalSet, i: int, chunk: Chunk) -> EpisodeLog:
    m = evalset.maps[i]
    meta = {
        "layout": chunk.layout,
        "map_index": i,
        "map_seed": m.seed,
        "evalset": evalset.name,
        "evalset_sha256": evalset.sha256,
        "policy": chunk.policy,
        "versions": versions(),
    }
    return EpisodeLog(
        meta=meta,
        start_cell=m.start_cell,
        item_cells=m.item_cells.tolist(),
        item_types=m.item_types.tolist(),
        hidden_values=m.values.tolist(),
        optimal_length=evalset.optimal_lengths[i],
    )


def play_lockstep(
    runner: PolicyProcess, evalset: EvalSet, indices: Sequence[int], chunk: Chunk
) -> list[EpisodeLog]:
    """The maps ``indices`` played at once through the batched core by a batched policy: one
    ``act_batch`` call a step for every map (an ended episode's row keeps its last observation,
    and its action is not used). Per episode the same log as :func:`play_episode` gives."""
    maps = [evalset.maps[i] for i in indices]
    logs = [_new_log(evalset, i, chunk) for i in indices]
    state = init_state(evalset.layout, maps)
    live = np.ones(len(maps), bool)
    obs = observe(state)
    limits = chunk.limits
    # A batched call answers for every live map at once: it has their budgets together, as
    # map-by-map play would give them one after another (a step's per map, an episode's per map).
    deadline = time.monotonic() + limits.episode_timeout * len(maps)

    def fail_live(e: PolicyFailure, when: str) -> None:
        for b in np.flatnonzero(live):
            logs[b].status = e.status
            logs[b].message = _short(f"{when}: the batched call failed for every live map: {e}")
        live[:] = False

    steps: list[tuple[np.ndarray, ...]] = []  # per step, (B,) columns of what it did
    try:
        runner.reset_batch(obs, min(limits.step_timeout, limits.episode_timeout) * len(maps))
    except PolicyFailure as e:
        fail_live(e, "reset")
    while live.any():
        step_no = len(steps)
        try:
            budget = min(limits.step_timeout * int(live.sum()), deadline - time.monotonic())
            actions, goals = runner.act_batch(obs, budget)
        except PolicyFailure as e:
            fail_live(e, f"step {step_no}")
            break
        bad = runner.invalid_rows(actions, goals) & live
        for b in np.flatnonzero(bad):
            logs[b].status = "invalid"
            logs[b].message = (
                f"step {int(state.steps[b])}: act_batch: invalid action {int(actions[b])} "
                f"or subgoal {int(goals[b])} in row {b}"
            )
            state.done[b] = True  # the scorer ends it; the core steps it no more
        live &= ~bad
        if chunk.keep_observations:
            for b in np.flatnonzero(live):
                logs[b].observations.append({k: v[b] for k, v in obs.items()})
        stepped = live.copy()
        t = step(state, np.where(live, actions, 0))
        inventory, pos = state.inventory.copy(), state.pos.copy()
        steps.append(
            (stepped, actions, goals, t["reward"], t["picked"], t["revealed"], inventory, pos)
        )
        ended = live & (t["terminated"] | t["truncated"])
        for b in np.flatnonzero(ended):
            logs[b].success = bool(t["terminated"][b])
        live &= ~ended
        obs = observe(state)
    if steps:  # each episode's columns, from the steps it took
        cols = [np.stack(c) for c in zip(*steps, strict=True)]  # each (T, B)
        took = cols[0]
        for j, log in enumerate(logs):
            rows = took[:, j]
            log.actions, log.subgoals = cols[1][rows, j].tolist(), cols[2][rows, j].tolist()
            log.rewards, log.picked = cols[3][rows, j].tolist(), cols[4][rows, j].tolist()
            log.revealed, log.inventory = cols[5][rows, j].tolist(), cols[6][rows, j].tolist()
            log.positions = cols[7][rows, j].tolist()
    if chunk.keep_observations:
        for row, log in enumerate(logs):
            log.observations.append({k: v[row] for k, v in obs.items()})
    return logs
