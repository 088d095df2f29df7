"""Scripted episodes on the tiny layout, and property tests of the rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmark.constants import Action
from benchmark.core.observation import SlotObserver, observe
from benchmark.core.rules import init_state, reset_slots, single_state, single_stepper, step
from benchmark.maps.generator import draw_maps, generate_map, generate_maps
from benchmark.maps.layouts import LAYOUT_NAMES, load_layout
from tests.conftest import make_map

U, D, L, R, RECALL = (int(a) for a in Action)

# tiny grid (cells are row * 5 + col):
#   #####
#   #S.a#   start (1,1); apple item 0 at (1,3)
#   #.#b#   banana item 1 at (2,3)
#   #a..#   apple item 2 at (3,1)
#   #####


def run(state, actions):
    return [step(state, np.array([a]))[0].item() for a in actions]


def test_step__moves_and_blocked_moves(tiny):
    s = init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])])
    ((reward, term, _trunc, picked, _),) = run(s, [U])  # border wall above: stays
    assert s.pos[0] == 6 and reward == -0.5 and not term and picked == -1
    run(s, [R])
    assert s.pos[0] == 7
    run(s, [D])  # wall below (2,2)
    assert s.pos[0] == 7 and s.steps[0] == 3


def test_step__pickup_reveals_the_type_and_pays_new_then_known(tiny):
    s = init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])])
    out = run(s, [R, R])
    assert out[1][0] == 1.0 and out[1][3] == 0  # new type: +1, picked item 0
    assert s.known[0].tolist() == [True, False, False, False, False]
    assert s.inventory[0] == 3
    obs = observe(s, 0)
    assert obs["known_values"].tolist() == [3, 0, 0, 0, 0]  # banana still hidden
    out = run(s, [L, L, D, D])  # to the second apple at (3,1)
    assert out[-1][0] == pytest.approx(0.1) and out[-1][3] == 2  # known type: +0.1
    assert s.inventory[0] == 6


def test_step__goal_adds_ten_to_the_pickup_and_terminates(tiny):
    s = init_state(tiny, [make_map(tiny, [3, 8, 0, 0, 0])])
    out = run(s, [R, R, D])
    reward, term, trunc, picked, revealed = out[-1]
    assert (reward, term, trunc, picked, revealed) == (11.0, True, False, 1, True)
    assert s.done[0]


def test_step__from_v1_the_goal_step_pays_ten_alone(tiny):
    """-v1 pays the paper's +10 on the goal step, without the pickup's +1 (or +0.1), in the
    batched core and in the single env's stepper alike."""
    import dataclasses

    v1 = dataclasses.replace(tiny, version=1)
    m = dataclasses.replace(make_map(tiny, [3, 8, 0, 0, 0]), layout=v1.key)
    s = init_state(v1, [m])
    out = run(s, [R, R, D])
    assert out[-1][:3] == (10.0, True, False) and out[0][0] == -0.5 and out[1][0] == 1.0
    one = single_state(v1, m)
    observer = SlotObserver(v1)
    observer.reset(one)
    f = single_stepper(one, observer.record)
    assert [f(a)[1] for a in (R, R, D)] == [-0.5, 1.0, 10.0]


def test_step__recall_returns_items_keeps_steps_and_knowledge(tiny):
    s = init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])])
    run(s, [R, R])
    out = run(s, [RECALL])
    assert out[0][0] == -1.0
    assert s.pos[0] == 6 and s.inventory[0] == 0 and s.present[0].all()
    assert s.steps[0] == 3 and s.recalls[0] == 1
    assert s.known[0, 0]  # knowledge stays
    out = run(s, [R, R])  # the apple is back, and now known: +0.1
    assert out[-1][0] == pytest.approx(0.1) and s.inventory[0] == 3


def test_step__truncates_at_the_horizon(tiny):
    s = init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])])
    out = run(s, [U] * tiny.horizon)
    assert [o[2] for o in out] == [False] * (tiny.horizon - 1) + [True]
    assert s.done[0]
    # an ended slot is left as it is
    before = s.copy()
    assert step(s, np.array([U]))[0]["reward"] == 0.0
    assert s.steps[0] == before.steps[0]


def test_step__negative_values_count(tiny):
    s = init_state(tiny, [make_map(tiny, [-5, 20, 0, 0, 0])])
    run(s, [R, R])
    assert s.inventory[0] == -5
    out = run(s, [D])
    assert s.inventory[0] == 15 and out[0][1]


@pytest.mark.parametrize("bad", [5, -1, 99])
def test_step__invalid_action_raises_and_changes_nothing(tiny, bad):
    s = init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])] * 2)
    before = s.copy()
    with pytest.raises(ValueError, match="invalid action"):
        step(s, np.array([0, bad]))
    assert np.array_equal(s.slots, before.slots)


ALLOWED_REWARDS = {-1.0, 1.0, 0.1, -0.5, 11.0, 10.1}
layouts = st.sampled_from(["maze", "no_walls", "cross", "unbalanced_cross"])


@settings(max_examples=40, deadline=None)
@given(layouts, st.integers(0, 2**40), st.lists(st.integers(0, 4), min_size=1, max_size=200))
def test_property__inventory_rewards_and_no_leak(name, seed, actions):
    layout = load_layout(name)
    m = generate_map(layout, seed)
    s = init_state(layout, [m])
    for a in actions:
        if s.done[0]:
            break
        t = step(s, np.array([a]))[0]
        assert round(float(t["reward"]), 6) in ALLOWED_REWARDS
        collected = ~s.present[0]
        assert s.inventory[0] == m.values[m.item_types[collected]].sum()
        obs = observe(s, 0)
        hidden = ~s.known[0]
        assert np.all(obs["known_values"][hidden] == 0)
        assert np.all(obs["known_values"][~hidden] == m.values[~hidden])
        for key in ("known_values", "goal"):
            # no unrevealed current value anywhere (histories are past values, drawn apart)
            assert not np.isin(m.values[hidden & (m.values != 0)], obs[key]).any()


@settings(max_examples=20, deadline=None)
@given(layouts, st.lists(st.integers(0, 2**40), min_size=2, max_size=6), st.integers(0, 2**32))
def test_property__batched_core_agrees_with_single_slots(name, seeds, action_seed):
    layout = load_layout(name)
    maps = [generate_map(layout, s) for s in seeds]
    batch = init_state(layout, maps)
    singles = [init_state(layout, [m]) for m in maps]
    rng = np.random.default_rng(action_seed)
    for _ in range(60):
        actions = rng.integers(0, 5, len(maps))
        tb = step(batch, actions)
        for k, s in enumerate(singles):
            ts = step(s, actions[k : k + 1])
            assert tb[k] == ts[0]
            assert batch.slots[k] == s.slots[0]
            assert np.array_equal(batch.present[k], s.present[0])


@settings(max_examples=20, deadline=None)
@given(layouts, st.integers(0, 2**40), st.lists(st.integers(-2, 6), min_size=1, max_size=200))
def test_property__single_stepper_is_step_on_a_batch_of_one(name, seed, actions):
    layout = load_layout(name)
    m = generate_map(layout, seed)
    fast, ref = single_state(layout, m), init_state(layout, [m])
    observer = SlotObserver(layout)
    observer.reset(fast)
    f = single_stepper(fast, observer.record)
    for a in actions:
        status, reward, term, trunc, picked, revealed, steps, recalls, inv = f(a)
        if ref.done[0]:
            assert status == 2
        elif not 0 <= a <= 4:
            assert status == 1
            with pytest.raises(ValueError):
                step(ref, np.array([a]))
        else:
            assert status == 0
            t = step(ref, np.array([a]))[0]
            assert (reward, term, trunc, picked, revealed) == t.item()
        s = ref.slots[0]
        assert (steps, recalls, inv) == (s["steps"], s["recalls"], s["inventory"])
        for k, v in observe(ref, 0).items():  # the kernel keeps the observation in step
            assert np.array_equal(observer.observe()[k], v), k
        assert np.array_equal(fast.slots, ref.slots)
        assert np.array_equal(fast.present, ref.present) and np.array_equal(fast.known, ref.known)


def test_single_stepper__needs_a_single_state(tiny):
    observer = SlotObserver(tiny)
    with pytest.raises(ValueError, match="single_state"):
        single_stepper(init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])]), observer.record)


def test_observe__positions_are_row_col_of_the_cells(tiny):
    s = init_state(tiny, [make_map(tiny, [3, 4, 0, 0, 0])] * 3)
    step(s, np.array([R, D, R]))
    cols = tiny.board.cols
    for index in (None, 1, np.array([0, 2]), slice(1, 3)):
        obs = observe(s, index)
        sl = slice(None) if index is None else index
        assert np.array_equal(obs["position"], np.stack(np.divmod(s.pos[sl], cols), -1))
        rc = obs["item_positions"]
        assert np.array_equal(rc[..., 0] * cols + rc[..., 1], s.item_cells[sl])
        assert obs["position"].dtype == np.int64 and obs["position"].flags.writeable


def _arrays(state):
    return {k: v for k, v in vars(state).items() if isinstance(v, np.ndarray)}


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_reset_slots__from_a_map_batch_is_from_its_maps(name):
    layout = load_layout(name)
    seeds = np.arange(100, 112)
    a = init_state(layout, draw_maps(layout, seeds))
    b = init_state(layout, generate_maps(layout, seeds.tolist()))
    rng = np.random.default_rng(1)
    for _ in range(3):
        for _ in range(30):
            actions = rng.integers(0, 5, len(seeds))
            assert np.array_equal(step(a, actions), step(b, actions))
        slots = np.flatnonzero(rng.random(len(seeds)) < 0.5)
        new = rng.integers(0, 2**62, len(slots))
        reset_slots(a, slots, draw_maps(layout, new))
        reset_slots(b, slots, generate_maps(layout, new.tolist()))
        for key, value in _arrays(a).items():
            other = _arrays(b)[key]
            assert value.dtype == other.dtype and np.array_equal(value, other), key
    assert a.cell_item.dtype == np.int8  # a batch's cell table: -1 or an item index


def test_reset_slots__a_map_batch_is_refused_for_what_maps_are_refused(tiny):
    s = init_state(tiny, draw_maps(tiny, [1, 2, 3]))
    before = s.copy()
    for slots, batch, match in [
        ([0, 0], draw_maps(tiny, [4, 5]), "once"),
        ([0, 1], draw_maps(tiny, [4]), "2 slots"),
        ([0], draw_maps(tiny, [2**63]), "does not fit"),
        ([0], draw_maps(load_layout("cross"), [4]), "layout"),
    ]:
        with pytest.raises(ValueError, match=match):
            reset_slots(s, slots, batch)
    for key, value in _arrays(before).items():
        assert np.array_equal(value, _arrays(s)[key]), key
