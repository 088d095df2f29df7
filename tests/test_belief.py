"""The belief planner: its beliefs, its exact cost-to-go, its legitimacy and its play."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmark.constants import ITEM_TYPES, NUM_TYPES, SUBGOAL_RECALL
from benchmark.core.solver import solve
from benchmark.envs.env import RecallGridEnv
from benchmark.experts import GreedyExpert, optimal_plan
from benchmark.experts.belief import BeliefPlanner, Graph, cost_to_go
from benchmark.experts.beliefs import fit_processes, predict, sample_scenarios
from benchmark.maps.generator import Map, generate_map
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout
from benchmark.maps.values import PROCESSES, sample_sequence
from benchmark.recording.episode import speed_of_path

# Training seeds only: 1_000_000_000 onwards is the evaluation set.
SEEDS = range(0, 1000)


def play(policy, layout, m: Map) -> list[dict]:
    """One dict per step: the action, the subgoal reported with it, and the step's info."""
    env = RecallGridEnv(layout)
    obs, info = env.reset(options={"map": m})
    policy.reset(obs, info)
    out = []
    done = False
    while not done:
        a = policy.act(obs)
        g = policy.subgoal() if hasattr(policy, "subgoal") else None
        obs, _, terminated, truncated, info = env.step(a)
        out.append({"action": a, "subgoal": g, "info": info})
        done = terminated or truncated
    return out


def speed(layout, m: Map, steps: list[dict]) -> float:
    info = steps[-1]["info"]
    return speed_of_path(info["is_success"], info["steps"], len(optimal_plan(layout, m)))


# Beliefs ------------------------------------------------------------------------------------


@pytest.mark.parametrize("process", PROCESSES)
def test_fit_processes__recover_parameters_on_long_histories(process):
    layout = load_layout("maze")
    true = layout.process_params(process)
    rng = np.random.default_rng(7)
    x = sample_sequence(rng, process, 20.0, true, 400)
    fit = {f.process: f for f in fit_processes(x)}[process]
    if process == "pure_normal":
        assert fit.params["mean"] == pytest.approx(20.0, abs=1.0)
    assert fit.params["sigma"] == pytest.approx(true["sigma"], rel=0.2)
    if process in ("gbm", "merton"):
        assert fit.params["mu"] == pytest.approx(true["mu"], abs=0.05)
    if process == "merton":
        assert 0.1 < fit.params["lambda"] < 0.8
        assert fit.params["jump_sigma"] == pytest.approx(true["jump_sigma"], rel=0.5)


@pytest.mark.parametrize("process", ["pure_normal", "progressive_normal"])
def test_predict__weighs_the_true_process_most_on_short_histories(process):
    layout = load_layout("maze")
    rng = np.random.default_rng(3)
    weights = np.zeros(len(PROCESSES))
    for _ in range(100):
        x = sample_sequence(rng, process, rng.uniform(8, 32), layout.process_params(process), 10)
        weights += [predict(x).weight_of(p) for p in PROCESSES]
    assert PROCESSES[int(np.argmax(weights))] == process


def test_predict__centres_on_a_flat_history_and_drops_log_models_for_nonpositive_values():
    x = np.array([10.0, -1.0, 12.0, 9.0, 11.0, 10.0, 8.0, 12.0, 10.0, 9.0])
    pred = predict(x)
    assert pred.weight_of("gbm") == pred.weight_of("merton") == 0.0
    draws = pred.sample(np.random.default_rng(0), 4000)
    assert np.mean(draws) == pytest.approx(x.mean(), abs=1.5)


def test_sample_scenarios__keep_revealed_values_and_the_generators_guarantees():
    layout = load_layout("unbalanced_cross")
    m = generate_map(layout, 5)
    preds = [predict(m.history[t]) for t in range(NUM_TYPES)]
    known = np.zeros(NUM_TYPES, bool)
    low = next(t for t in np.unique(m.item_types) if m.values[t] < layout.goal_score)
    known[low] = True
    known_values = np.where(known, m.values, 0.0)
    rng = np.random.default_rng(0)
    s = sample_scenarios(layout, preds, known, known_values, m.item_types, rng, 32)
    assert len(s) == 30  # a multiple of the 3 jackpot candidates
    assert np.all(s[:, low] == m.values[low])
    item_values = s[:, m.item_types]
    jackpots = item_values >= layout.goal_score
    assert np.all(jackpots.sum(axis=1) == 1)
    assert not jackpots[:, list(m.item_types).index(low)].any()
    assert sorted(np.bincount(np.argmax(jackpots, axis=1), minlength=4).tolist()) == [0, 10, 10, 10]


# Exact cost-to-go ---------------------------------------------------------------------------


@pytest.mark.parametrize("layout_name", ["maze", "cross"])
def test_cost_to_go__matches_the_solver(layout_name):
    layout = load_layout(layout_name)
    graph = Graph.of(layout)
    rng = np.random.default_rng(1)
    for seed in (1, 2):
        m = generate_map(layout, seed)
        cells = graph.index[m.item_cells]
        cost = cost_to_go(graph, cells, m.item_values()[None], layout.goal_score)[0]
        start = graph.index[m.start_cell]
        item_at = {int(c): i for i, c in enumerate(cells)}
        checked = 0
        while checked < 25:
            mask = int(rng.integers(1 << len(cells)))
            c = int(rng.integers(len(graph.cells)))
            collected = np.array([(mask >> i) & 1 for i in range(len(cells))], bool)
            if (c in item_at and not collected[item_at[c]]) or m.item_values()[
                collected
            ].sum() >= layout.goal_score:
                continue
            plan = solve(
                layout.board.move,
                m.item_cells,
                m.item_values(),
                layout.goal_score,
                int(graph.cells[c]),
                m.start_cell,
                collected,
            )
            assert plan is not None
            assert len(plan) == min(int(cost[mask, c]), 1 + int(cost[0, start]))
            checked += 1


# Legitimacy and play ------------------------------------------------------------------------


def _with_value(m: Map, t: int, value: float) -> Map:
    values = m.values.copy()
    values[t] = value
    return dataclasses.replace(m, values=values)


@pytest.mark.parametrize("layout_name", ["maze", "cross", "unbalanced_cross"])
def test_belief_planner__never_reads_a_hidden_value(layout_name):
    layout = load_layout(layout_name)
    m = generate_map(layout, 11)
    first = play(BeliefPlanner(layout, scenarios=16), layout, m)
    # The last type it reveals (or any present type it never reveals) stays hidden longest.
    order = []
    for s in first:
        for name in s["info"]["revealed"]:
            if name not in order:
                order.append(name)
    hidden = [t for t in np.unique(m.item_types) if ITEM_TYPES[t] not in order]
    t = hidden[0] if hidden else ITEM_TYPES.index(order[-1])
    other = _with_value(m, t, m.values[t] + 7.0)
    second = play(BeliefPlanner(layout, scenarios=16), layout, other)
    reveal = next(
        (k for k, s in enumerate(first) if ITEM_TYPES[t] in s["info"]["revealed"]), len(first) - 1
    )
    assert [s["action"] for s in first[: reveal + 1]] == [s["action"] for s in second[: reveal + 1]]


def test_belief_planner__is_deterministic_given_its_seed():
    layout = load_layout("no_walls")
    m = generate_map(layout, 21)
    a = [s["action"] for s in play(BeliefPlanner(layout, seed=3), layout, m)]
    b = [s["action"] for s in play(BeliefPlanner(layout, seed=3), layout, m)]
    assert a == b


@pytest.mark.parametrize("layout_name", LAYOUT_NAMES)
def test_belief_planner__succeeds_on_every_layout(layout_name):
    layout = load_layout(layout_name)
    for seed in SEEDS[:4]:
        steps = play(BeliefPlanner(layout), layout, generate_map(layout, seed))
        assert steps[-1]["info"]["is_success"]


def test_belief_planner__recalls_after_a_low_reveal_and_beats_greedy_on_unbalanced_cross():
    layout = load_layout("unbalanced_cross")
    ours, greedy = [], []
    for seed in SEEDS[:12]:
        m = generate_map(layout, seed)
        steps = play(BeliefPlanner(layout), layout, m)
        ours.append(speed(layout, m, steps))
        greedy.append(speed(layout, m, play(GreedyExpert(layout), layout, m)))
        # Every recall comes straight after a pickup, and is reported as the recall subgoal.
        for k, s in enumerate(steps):
            if s["action"] == 4:
                assert s["subgoal"] == SUBGOAL_RECALL
                assert steps[k - 1]["info"]["picked"] >= 0
        assert ours[-1] >= greedy[-1]
    assert np.mean(ours) > np.mean(greedy)
