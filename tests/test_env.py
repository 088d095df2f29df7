"""The gymnasium face: registry-wide conformance, determinism, golden trajectory, vector env."""

from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import FlattenObservation

import benchmark
from benchmark.constants import ITEM_TYPES
from benchmark.core.observation import observe
from benchmark.core.rules import init_state, step
from benchmark.envs.env import RecallGridEnv
from benchmark.experts import GreedyExpert
from benchmark.maps.generator import generate_map
from benchmark.maps.layouts import load_layout
from tests.conftest import make_map

IDS = [f"RecallGrid/{name}-v0" for name in benchmark.ENV_LAYOUTS]
GOLDEN = Path(__file__).parent / "data" / "golden_maze_seed7.json"


@pytest.mark.parametrize("env_id", IDS)
def test_registry__check_env_passes(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)


def _rollout(env, seed, n=80):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        obs, r, term, trunc, info = env.step(int(rng.integers(5)))
        assert env.observation_space.contains(obs)
        out.append((r, term, trunc, {k: v.tolist() for k, v in obs.items()}))
        if term or trunc:
            obs, _info = env.reset()
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_registry__same_seed_same_episode(env_id):
    assert _rollout(gym.make(env_id), 123) == _rollout(gym.make(env_id), 123)
    assert _rollout(gym.make(env_id), 123) != _rollout(gym.make(env_id), 124)


@pytest.mark.parametrize("env_id", IDS)
def test_registry__pickles_and_renders(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.step(1)[1] == env.step(1)[1]
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    text = gym.make(env_id, render_mode="ansi")
    text.reset(seed=1)
    assert "@" in text.render()


def _golden_episode():
    env = RecallGridEnv("maze")
    expert = GreedyExpert(env.layout)
    obs, info = env.reset(seed=7)
    steps = []
    done = False
    while not done:
        a = expert.act(obs)
        obs, r, term, trunc, info = env.step(a)
        steps.append([a, r, info["inventory"], expert.subgoal(), obs["position"].tolist()])
        done = term or trunc
    return {"seed": 7, "layout": "maze", "steps": steps, "success": term}


def test_golden__greedy_on_maze_seed_7_matches_the_committed_trajectory():
    assert _golden_episode() == json.loads(GOLDEN.read_text())


def test_observation__is_a_fresh_copy_holding_no_hidden_value():
    env = RecallGridEnv("cross")
    obs, _ = env.reset(seed=3)
    obs["walls"][:] = 0  # the caller owns its copy
    obs2, *_ = env.step(0)
    assert obs2["walls"].any()
    assert not obs["known_types"].any() and not obs["known_values"].any()


@pytest.mark.parametrize("bad", [5, -1, 2.0, None, True, np.array([1, 2]), "up"])
def test_step__invalid_action_is_refused_with_a_clear_error(bad):
    env = RecallGridEnv("maze")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="invalid action"):
        env.step(bad)


def test_step__after_the_end_asks_for_reset():
    env = RecallGridEnv("maze")
    env.reset(seed=0)
    for _ in range(env.layout.horizon):
        env.step(0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_flatten_wrapper__gives_a_vector():
    env = FlattenObservation(gym.make("RecallGrid/Cross-v0"))
    obs, _ = env.reset(seed=0)
    assert obs.ndim == 1 and env.observation_space.contains(obs)


def test_vector_env__make_vec_steps_and_autoresets_in_the_same_step():
    venv = gym.make_vec("RecallGrid/Cross-v0", num_envs=4, vectorization_mode="vector_entry_point")
    obs, info = venv.reset(seed=0)
    assert obs["position"].shape == (4, 2)
    assert info["map_seed"].tolist() == [0, 1, 2, 3]
    single = RecallGridEnv("cross")
    _s_obs, _ = single.reset(seed=2)
    ended = 0
    for _ in range(170):
        obs, _r, term, trunc, info = venv.step(np.zeros(4, np.int64))
        ended += int(np.sum(term | trunc))
        assert venv.observation_space.contains(obs)
    assert ended == 4  # all four hit the horizon once, and were replaced by new maps
    assert info["steps"].max() < 160


def test_vector_env__matches_single_envs_step_for_step():
    venv = gym.make_vec("RecallGrid/Maze-v0", num_envs=3, vectorization_mode="vector_entry_point")
    vobs, _ = venv.reset(seed=10)
    singles = [RecallGridEnv("maze") for _ in range(3)]
    [e.reset(seed=10 + k)[0] for k, e in enumerate(singles)]
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.integers(0, 5, 3)
        vobs, vr, _vterm, _vtrunc, _ = venv.step(a)
        for k, e in enumerate(singles):
            o, r, term, trunc, _ = e.step(int(a[k]))
            if term or trunc:
                return
            assert r == vr[k]
            for key in o:
                assert np.array_equal(o[key], vobs[key][k])


def _info_from_state(state, goal, picked):
    s = state.slots[0]
    return {
        "inventory": float(s["inventory"]),
        "revealed": [ITEM_TYPES[t] for t in np.flatnonzero(state.known[0])],
        "recalls": int(s["recalls"]),
        "map_seed": int(s["seed"]),
        "is_success": bool(s["inventory"] >= goal),
        "steps": int(s["steps"]),
        "picked": picked,
    }


@pytest.mark.parametrize("layout", list(benchmark.ENV_LAYOUTS.values()))
def test_step__agrees_with_the_batched_core_and_observe_step_for_step(layout):
    # The env steps through a fast path (compiled entry point, incremental observation record);
    # it must give exactly what rules.step and observe give on a parallel state.
    env = RecallGridEnv(layout)
    rng = np.random.default_rng(5)
    for episode in range(6):
        obs, info = env.reset(seed=40 + episode)
        ref = init_state(env.layout, [generate_map(env.layout, 40 + episode)])
        assert info == _info_from_state(ref, env.layout.goal_score, -1)
        _assert_same_obs(obs, observe(ref, 0))
        p_recall = (0.02, 0.2)[episode % 2]  # long walks that pick up, and frequent recalls
        done = False
        while not done:
            a = 4 if rng.random() < p_recall else int(rng.integers(4))
            action = (a, np.int64(a), np.int32(a))[int(rng.integers(3))]
            obs, r, term, trunc, info = env.step(action)
            t = step(ref, np.array([a]))[0]
            assert (r, term, trunc) == (t["reward"], t["terminated"], t["truncated"])
            assert type(r) is float and type(term) is bool and type(trunc) is bool
            assert info == _info_from_state(ref, env.layout.goal_score, int(t["picked"]))
            _assert_same_obs(obs, observe(ref, 0))
            assert env.observation_space.contains(obs)
            done = term or trunc
        assert np.array_equal(env.state.slots, ref.slots)


def _assert_same_obs(obs, expected):
    assert list(obs) == list(expected)
    for k, v in expected.items():
        assert obs[k].dtype == v.dtype and obs[k].shape == v.shape, k
        assert np.array_equal(obs[k], v), k
        assert obs[k].flags.c_contiguous and obs[k].flags.aligned and obs[k].flags.writeable, k


def test_step__reaching_the_goal_terminates_through_the_env(tiny):
    env = RecallGridEnv(tiny)
    obs, _ = env.reset(options={"map": make_map(tiny, [3, 8, 0, 0, 0])})
    rewards = [env.step(a)[1] for a in (3, 3, 1)]  # right, right onto apple 0, down onto banana
    assert rewards == [-0.5, 1.0, 11.0]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_observations__share_no_memory_within_or_across_steps():
    env = RecallGridEnv("maze")
    seen = [env.reset(seed=2)[0]]
    for a in (4, 0, 1, 2, 3, 4):
        seen.append(env.step(a)[0])
    arrays = [v for obs in seen for v in obs.values()]
    for i, x in enumerate(arrays):
        for y in arrays[i + 1 :]:
            assert not np.shares_memory(x, y)


@pytest.mark.parametrize("bad", [np.int64(5), np.int64(-1), 2**70])
def test_step__out_of_range_int_actions_are_refused_and_change_nothing(bad):
    env = RecallGridEnv("maze")
    env.reset(seed=0)
    env.step(1)
    before = env.state.copy()
    with pytest.raises(ValueError, match="invalid action"):
        env.step(bad)
    assert np.array_equal(env.state.slots, before.slots)
    assert env.step(np.int64(1))[-1]["steps"] == 2


def test_step_before_reset__raises_reset_needed():
    env = RecallGridEnv("maze", render_mode="ansi")
    for call in (lambda: env.step(0), env.render, lambda: env.state):
        with pytest.raises(gym.error.ResetNeeded):
            call()
    with pytest.raises(RuntimeError):  # also a RuntimeError, as before
        env.step(0)


def test_pickled_env__continues_the_same_episode():
    env = RecallGridEnv("cross")
    env.reset(seed=4)
    for a in (3, 3, 4, 1):
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(3)
    for _ in range(40):
        a = int(rng.integers(5))
        o1, r1, te1, tr1, i1 = env.step(a)
        o2, r2, te2, tr2, i2 = clone.step(a)
        assert (r1, te1, tr1, i1) == (r2, te2, tr2, i2)
        _assert_same_obs(o2, o1)
        if te1 or tr1:
            break
    # The clone's state is still the one its compiled step and reset write (views of one record).
    for e in (env, clone):
        e.reset(seed=9)
        for a in (0, 3, 3, 1, 4, 2):
            e.step(a)
    assert np.array_equal(clone.state.slots, env.state.slots)
    assert np.array_equal(clone.state.present, env.state.present)


def _episodes(env, peek: bool, n: int = 600):
    """``n`` random steps over several episodes, ``env.state`` read after each step if ``peek``."""
    obs, info = env.reset(seed=5)
    rng = np.random.default_rng(1)
    out = [(obs, info)]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(int(rng.integers(5)))
        out.append((obs, r, term, trunc, info))
        if peek:
            out.append(env.state.slots.copy())
        if term or trunc:
            out.append(env.reset())
    return out


def test_reset__in_place_or_fresh_state_plays_the_same_episodes():
    # An env whose state nobody sees starts each episode over in place; one whose state is
    # read every step gets a fresh state each episode. Both play exactly the same.
    quiet, peeked = _episodes(RecallGridEnv("maze"), False), _episodes(RecallGridEnv("maze"), True)
    peeked = [x for x in peeked if not isinstance(x, np.ndarray)]
    assert len(quiet) == len(peeked)
    for a, b in zip(quiet, peeked, strict=True):
        _assert_same_obs(a[0], b[0])
        assert a[1:] == b[1:]


def test_reset__a_kept_state_or_copy_keeps_its_episode():
    env = RecallGridEnv("maze")
    env.reset(seed=1)
    env.reset(seed=2)  # in place: nobody has seen the state
    for a in (0, 1, 2, 3):
        env.step(a)
    kept = env.state
    snapshot = kept.copy()
    env.reset(seed=3)
    env.step(0)
    assert env.state is not kept
    for name in ("slots", "present", "known", "values", "history", "item_cells", "cell_item"):
        assert np.array_equal(getattr(kept, name), getattr(snapshot, name)), name


def test_copy__goes_on_with_the_same_episode_on_its_own():
    env = RecallGridEnv("no_walls")
    env.reset(seed=3)
    clone = copy.copy(env)
    assert clone.layout is env.layout and clone.state is not env.state
    rng = np.random.default_rng(0)
    for _ in range(60):  # the clone picks items up; the original walks up to the border
        clone.step(int(rng.integers(4)))
        obs = env.step(0)[0]
        _assert_same_obs(obs, observe(env.state, 0))
    assert env.state.present.all() and not clone.state.present.all()
    twin, other = copy.copy(env), copy.deepcopy(env)
    for a in (1, 1, 3, 4, 2):
        results = [e.step(a) for e in (env, twin, other)]
        for r in results[1:]:
            _assert_same_obs(r[0], results[0][0])
            assert r[1:] == results[0][1:]


def test_reset__a_refused_map_or_seed_leaves_the_episode_as_it_was():
    env = RecallGridEnv("maze")
    env.reset(seed=6)
    obs = env.step(1)[0]
    rng_state = env.np_random.bit_generator.state
    wrong = generate_map(load_layout("cross"), 0)
    with pytest.raises(ValueError, match="layout 'cross'"):
        env.reset(options={"map": wrong})
    with pytest.raises(ValueError, match="2\\*\\*63"):
        env.reset(seed=2**63)
    with pytest.raises(ValueError, match="2\\*\\*63"):
        env.reset(options={"map": generate_map(env.layout, 2**63)})
    assert env.np_random.bit_generator.state == rng_state  # not reseeded either
    next_obs, _, _, _, info = env.step(0)
    assert info["map_seed"] == 6 and info["steps"] == 2
    assert np.array_equal(next_obs["history"], obs["history"])
    _assert_same_obs(next_obs, observe(env.state, 0))
