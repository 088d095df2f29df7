"""The experts: greedy always succeeds; optimal is exact against brute force over the rules."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from benchmark.core.rules import init_state, step
from benchmark.envs.env import RecallGridEnv
from benchmark.experts import OptimalExpert, optimal_plan
from benchmark.experts.rollout import greedy_batch, run_batch
from benchmark.maps.generator import generate_map
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout, parse_layout


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_greedy__reaches_the_goal_on_1000_maps_within_the_horizon(name):
    layout = load_layout(name)
    maps = [generate_map(layout, s) for s in range(1000)]
    r = run_batch(layout, maps, greedy_batch)
    assert r.success.all()
    assert (r.final.recalls == 0).all()
    assert r.lengths.max() <= layout.horizon


def _random_small_layout(rng) -> str:
    rows, cols = 4, 5
    cells = [["." for _ in range(cols)] for _ in range(rows)]
    for _ in range(rng.integers(0, 5)):
        cells[rng.integers(rows)][rng.integers(cols)] = "#"
    free = [(r, c) for r in range(rows) for c in range(cols) if cells[r][c] == "."]
    picks = rng.choice(len(free), size=min(len(free), 6), replace=False)
    sr, sc = free[picks[0]]
    cells[sr][sc] = "S"
    for k, p in enumerate(picks[1:]):
        r, c = free[p]
        cells[r][c] = "abchg"[k % 5]
    grid = "\n".join("".join(row) for row in cells)
    return f"""name: small
version: 0
horizon: 40
goal_score: 30
history_length: 2
random_start: false
random_item_values: true
random_item_positions: false
value_scheme: standard
processes: pure_normal
level: -5 25
jackpot: 0 0
pure_normal.sigma: 10
grid:
{grid}
"""


def _brute_force(layout, m) -> int | None:
    """Shortest episode by breadth-first search over real core states (via rules.step)."""
    start = init_state(layout, [m])
    key = lambda s: (int(s.pos[0]), s.present[0].tobytes())  # noqa: E731
    seen = {key(start)}
    todo = deque([(start, 0)])
    while todo:
        s, d = todo.popleft()
        for a in range(5):
            nxt = s.copy()
            t = step(nxt, np.array([a]))[0]
            if t["terminated"]:
                return d + 1
            if t["truncated"] or key(nxt) in seen:
                continue
            seen.add(key(nxt))
            todo.append((nxt, d + 1))
    return None


def test_optimal__matches_brute_force_on_random_small_maps():
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 60:
        try:
            layout = parse_layout(_random_small_layout(rng))
        except ValueError:
            continue  # an unreachable item: draw another layout
        m = generate_map(layout, int(rng.integers(2**32)))
        try:
            plan = len(optimal_plan(layout, m))
        except ValueError:
            plan = None
        assert plan == _brute_force(layout, m)
        checked += 1


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_optimal_expert__follows_its_plan_to_the_goal(name):
    layout = load_layout(name)
    env = RecallGridEnv(layout)
    expert = OptimalExpert(layout)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        expert.reset(obs, {"map": env._map})
        n = 0
        while True:
            obs, _r, term, trunc, _ = env.step(expert.act(obs))
            n += 1
            if term or trunc:
                break
        assert term and n == len(optimal_plan(layout, env._map))


def test_per_row__a_row_whose_episode_ended_is_not_called_again():
    """``PerRow`` plays each row with its own instance, and leaves an ended row (its steps
    stay put) alone."""
    from benchmark.experts import PerRow

    calls: list[int] = []

    class Counting:
        def __init__(self) -> None:
            self.n = 0

        def act(self, obs):
            self.n += 1
            calls.append(int(obs["steps"][0]))
            return self.n % 4

    rows = PerRow(Counting)
    obs = {"position": np.zeros((3, 2), np.int64), "steps": np.zeros((3, 1), np.int64)}
    rows.reset_batch(obs)
    assert rows.act_batch(obs).tolist() == [1, 1, 1]
    obs["steps"][[0, 2]] = 1  # row 1 has ended: its observation is the last one, again
    assert rows.act_batch(obs).tolist() == [2, 1, 2]
    assert calls == [0, 0, 0, 1, 1]
    assert rows.subgoal_batch().tolist() == [-2, -2, -2]
