"""A greedy policy that kills the scoring process once, for the scorer's resume tests.

Set by environment variables (the policy runs in a process spawned by the scorer, which inherits
them):

- ``RECALLGRID_TEST_PLAYED``: a file to which ``<layout> <map index>`` is appended at the start
  of every episode played (the index found from the first observation: it is never given);
- ``RECALLGRID_TEST_KILL_AT``: the map index whose start kills the scorer (with ``SIGKILL``, so
  that nothing in it can clean up), once: only while the file ``RECALLGRID_TEST_MARKER`` does not
  exist, which the kill creates;
- ``RECALLGRID_TEST_SCORER_PID``: the process to kill (by default the policy's parent).
"""

from __future__ import annotations

import os
import signal

from benchmark.experts import GreedyExpert


def map_index(layout, observation):
    """Which evaluation map this is, found by its first observation (this trusted test policy
    runs with --no-sandbox and may read the evaluation set; a submission cannot)."""
    from benchmark.scoring.evalsets import load_evalset

    cols = observation["walls"].shape[1]
    start = int(observation["position"][0] * cols + observation["position"][1])
    for i, m in enumerate(load_evalset(layout).maps):
        same = (m.history == observation["history"]).all() and m.start_cell == start
        if same and (m.item_cells == _cells(observation)).all():
            return i
    raise LookupError("not an evaluation map")


def _cells(observation):
    cols = observation["walls"].shape[1]
    return observation["item_positions"][:, 0] * cols + observation["item_positions"][:, 1]


class Interrupting:
    def __init__(self, layout):
        self.inner = GreedyExpert(layout)
        self.played = os.environ.get("RECALLGRID_TEST_PLAYED")
        self.kill_at = int(os.environ.get("RECALLGRID_TEST_KILL_AT", "-1"))
        self.marker = os.environ.get("RECALLGRID_TEST_MARKER")
        self.pid = int(os.environ.get("RECALLGRID_TEST_SCORER_PID", "0")) or os.getppid()

    def reset(self, observation, info):
        index = map_index(info["layout"], observation)
        if self.played:
            with open(self.played, "a") as f:
                f.write(f"{info['layout']} {index}\n")
        if index == self.kill_at and self.marker and not os.path.exists(self.marker):
            with open(self.marker, "w") as f:
                f.write("killed\n")
            os.kill(self.pid, signal.SIGKILL)
        self.inner.reset(observation, info)

    def act(self, observation):
        return self.inner.act(observation)

    def subgoal(self):
        return self.inner.subgoal()


def interrupting(layout):
    return Interrupting(layout)
