"""The gymnasium face: registry-wide conformance, determinism, golden trajectory, vector env."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import FlattenObservation

import benchmark
from benchmark.env import RecallGridEnv
from benchmark.experts import GreedyExpert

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
