"""The vector env: gymnasium's autoreset modes, info masks, wrappers, and the registered limit.

The reference is gymnasium's own ``SyncVectorEnv`` over single ``RecallGridEnv`` instances that
play the same maps (``reset(options={"map": m})``), so every mode is checked against gymnasium's
implementation of it, info and its ``_key`` masks included.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import (
    check_returned_data_not_reused,
    check_space_limit,
    data_equivalence,
)
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import vector as vw

import benchmark
from benchmark.envs import RecallGridEnv, RecallGridVectorEnv
from benchmark.experts.greedy import cells, greedy_choice
from benchmark.maps import generate_map, load_layout
from benchmark.maps.layouts import Layout, parse_layout
from tests.conftest import TINY

MODES = list(AutoresetMode)
INFO_KEYS = ("inventory", "recalls", "steps", "map_seed", "is_success", "picked", "revealed")


class _SlotEnv(gym.Wrapper):
    """One slot of the reference: a reset without a seed plays the next map of a seed stream
    shared by all slots (as the vector env draws from its generator, in slot order), and info
    says ``revealed`` as the vector env does (the step revealed a type)."""

    def __init__(self, layout: Layout, stream: np.random.Generator) -> None:
        super().__init__(RecallGridEnv(layout))
        self.layout, self.stream, self._known = layout, stream, 0

    def reset(self, *, seed=None, options=None):
        s = seed if seed is not None else int(self.stream.integers(2**62))
        obs, info = self.env.reset(options={"map": generate_map(self.layout, s)})
        self._known = 0
        return obs, self._info(info, False)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        known, self._known = self._known, len(info["revealed"])
        return obs, reward, terminated, truncated, self._info(info, self._known > known)

    @staticmethod
    def _info(info, revealed):
        kinds = {"inventory": float, "is_success": bool, "revealed": bool}
        info = {**info, "revealed": revealed}
        return {k: kinds.get(k, int)(info[k]) for k in INFO_KEYS}


def _reference(layout: Layout, n: int, seed: int, mode: AutoresetMode) -> SyncVectorEnv:
    stream = seeding.np_random(seed)[0]  # what the vector env's reset(seed=seed) seeds
    return SyncVectorEnv([lambda: _SlotEnv(layout, stream) for _ in range(n)], autoreset_mode=mode)


def _tiny() -> Layout:
    return parse_layout(TINY, source="tiny.txt")


def _actions(layout: Layout, obs: dict, rng: np.random.Generator) -> np.ndarray:
    """Greedy moves in even slots (they reach the goal), random actions with recalls in odd ones
    (they run into the horizon)."""
    cols = layout.board.cols
    greedy, _ = greedy_choice(
        layout,
        cells(obs["position"], cols),
        cells(obs["item_positions"], cols),
        obs["items_present"].astype(bool),
    )
    actions = rng.integers(0, 5, len(greedy))
    actions[::2] = greedy[::2]
    return actions.astype(np.int64)


def _assert_same(a, b, what: str) -> None:
    assert data_equivalence(a, b, exact=True), f"{what} differs:\n{a}\n{b}"


@pytest.mark.parametrize("mode", MODES, ids=[m.name for m in MODES])
@pytest.mark.parametrize("layout", ["tiny", "cross"])
def test_vector_env__every_autoreset_mode_matches_sync_vector_env_of_single_envs(layout, mode):
    lay = _tiny() if layout == "tiny" else load_layout(layout)
    n, seed = 6, 11
    venv = RecallGridVectorEnv(lay, n, autoreset_mode=mode)
    ref = _reference(lay, n, seed, mode)
    assert venv.metadata["autoreset_mode"] is mode
    obs, info = venv.reset(seed=seed)
    robs, rinfo = ref.reset(seed=seed)
    _assert_same(obs, robs, "reset obs")
    _assert_same(info, rinfo, "reset info")
    rng = np.random.default_rng(3)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(3 * lay.horizon):
        actions = _actions(lay, obs, rng)
        out, rout = venv.step(actions), ref.step(actions)
        names = ("obs", "reward", "terminated", "truncated", "info")
        for name, a, b in zip(names, out, rout, strict=True):
            _assert_same(a, b, f"step {t} {name}")
        obs, _, terminated, truncated, info = out
        ends["terminated"] += int(terminated.sum())
        ends["truncated"] += int(truncated.sum())
        assert venv.observation_space.contains(obs)
        done = terminated | truncated
        if mode is AutoresetMode.DISABLED and done.any():
            # the sync env pops reset_mask from the options it is given: one dict each
            _assert_same(
                venv.reset(options={"reset_mask": done}),
                ref.reset(options={"reset_mask": done.copy()}),
                f"step {t} partial reset",
            )
    assert ends["terminated"] >= n // 2 and ends["truncated"] >= n // 2


def test_vector_env__long_random_rollout_matches_single_envs_with_fresh_arrays():
    """Random actions (recalls included) through several episodes of every slot on maze (random
    starts, ten items): step for step what single ``RecallGridEnv`` instances on the same maps
    give, and every returned array is new memory, shared with no earlier return, no other key,
    nor the env's state."""
    lay = load_layout("maze")
    n, seed = 16, 3
    venv, ref = RecallGridVectorEnv(lay, n), _reference(lay, n, seed, AutoresetMode.NEXT_STEP)
    out, rout = venv.reset(seed=seed), ref.reset(seed=seed)
    _assert_same(out, rout, "reset")
    state = [v for v in vars(venv.state).values() if isinstance(v, np.ndarray)]
    rng = np.random.default_rng(7)
    previous: list[np.ndarray] = []
    resets = 0
    for t in range(3 * lay.horizon):
        actions = rng.integers(0, 5, n)
        out, rout = venv.step(actions), ref.step(actions)
        names = ("obs", "reward", "terminated", "truncated", "info")
        for name, a, b in zip(names, out, rout, strict=True):
            _assert_same(a, b, f"step {t} {name}")
        resets += int((out[4]["steps"] == 0).sum())
        arrays = [*out[0].values(), *out[1:4], *out[4].values()]
        for i, x in enumerate(arrays):
            others = arrays[i + 1 :] + previous + state
            assert not any(np.shares_memory(x, y) for y in others), f"step {t}"
        previous = arrays
    assert resets >= 2 * n  # every slot autoreset at least twice


def test_vector_env__next_step_ignores_the_action_of_a_slot_awaiting_reset():
    venv = RecallGridVectorEnv(_tiny(), 2)
    venv.reset(seed=0)
    for _ in range(venv.layout.horizon):
        _, _, terminated, truncated, _ = venv.step(np.array([4, 0]))  # recall: never the goal
    assert truncated.tolist() == [True, True] and not terminated.any()
    obs, reward, terminated, truncated, info = venv.step(np.array([99, -3]))  # out of range
    assert reward.tolist() == [0.0, 0.0] and not (terminated | truncated).any()
    assert info["steps"].tolist() == [0, 0] and info["picked"].tolist() == [-1, -1]
    assert obs["steps"].tolist() == [[0], [0]]
    with pytest.raises(ValueError, match="invalid action 99"):
        venv.step(np.array([0, 99]))  # now live: refused


def test_vector_env__disabled_keeps_ended_slots_ended_until_a_masked_reset():
    venv = RecallGridVectorEnv(_tiny(), 3, autoreset_mode="DISABLED")
    venv.reset(seed=0)
    for _ in range(venv.layout.horizon):
        venv.step(np.array([4, 4, 4]))
    with pytest.raises(RuntimeError, match=r"slots \[0, 1, 2\] have ended"):
        venv.step(np.array([4, 4, 4]))
    obs, info = venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert info["_steps"].tolist() == [False, True, False]
    assert info["map_seed"][[0, 2]].tolist() == [0, 0]  # zeros outside the mask
    assert obs["steps"][:, 0].tolist() == [venv.layout.horizon, 0, venv.layout.horizon]
    with pytest.raises(RuntimeError, match=r"slots \[0, 2\] have ended"):
        venv.step(np.array([4, 4, 4]))


def test_vector_env__same_step_gives_final_obs_and_final_info_with_masks():
    venv = RecallGridVectorEnv(_tiny(), 2, autoreset_mode=AutoresetMode.SAME_STEP)
    venv.reset(seed=0)
    horizon = venv.layout.horizon
    for _ in range(horizon - 1):
        _, _, _, _, info = venv.step(np.array([4, 4]))
        assert "final_obs" not in info
    before = venv.state.seed.copy()
    obs, _, _, truncated, info = venv.step(np.array([4, 4]))
    assert truncated.tolist() == [True, True]
    assert info["_final_obs"].tolist() == [True, True] == info["_final_info"].tolist()
    assert [o["steps"].tolist() for o in info["final_obs"]] == [[horizon], [horizon]]
    assert info["final_info"]["steps"].tolist() == [horizon, horizon]
    assert info["final_info"]["map_seed"].tolist() == before.tolist()
    assert info["final_info"]["_steps"].tolist() == [True, True]
    assert obs["steps"].tolist() == [[0], [0]] and info["steps"].tolist() == [0, 0]
    assert (info["map_seed"] != before).all()


@pytest.mark.parametrize("mode", MODES, ids=[m.name for m in MODES])
def test_vector_env__info_has_a_mask_for_every_key_and_picked_revealed_match_the_obs(mode):
    lay = load_layout("maze")  # two items of each type: pickups that reveal nothing
    venv = RecallGridVectorEnv(lay, 8, autoreset_mode=mode)
    obs, info = venv.reset(seed=5)
    rng = np.random.default_rng(0)
    picks = reveals = 0
    for _ in range(2 * lay.horizon):
        assert all(f"_{k}" in info and info[f"_{k}"].dtype == np.bool_ for k in INFO_KEYS)
        assert all(info[f"_{k}"].all() for k in INFO_KEYS)
        new, _, terminated, truncated, info = venv.step(a := _actions(lay, obs, rng))
        fresh = info["steps"] == 0  # autoreset: the new episode's first observation
        gone = obs["items_present"].astype(bool) & ~new["items_present"].astype(bool)
        for b in np.flatnonzero(~fresh & (a != 4)):
            assert info["picked"][b] == (np.flatnonzero(gone[b])[0] if gone[b].any() else -1)
            learnt = new["known_types"][b].sum() - obs["known_types"][b].sum()
            assert info["revealed"][b] == (learnt == 1)
        assert (info["picked"][fresh] == -1).all() and not info["revealed"][fresh].any()
        picks += int((info["picked"] >= 0).sum())
        reveals += int(info["revealed"].sum())
        obs = new
        if mode is AutoresetMode.DISABLED and (terminated | truncated).any():
            obs, info = venv.reset(options={"reset_mask": terminated | truncated})
            assert all((info[f"_{k}"] == (terminated | truncated)).all() for k in INFO_KEYS)
            info = {f"_{k}": np.ones(8, bool) for k in INFO_KEYS}  # the next step's masks
    assert picks > reveals > 0


def test_vector_env__maps_are_todays_seeds_s_s1_then_draws_from_np_random():
    lay = _tiny()
    venv = RecallGridVectorEnv(lay, 4, autoreset_mode="SameStep")
    venv.reset(seed=100)
    assert venv.state.seed.tolist() == [100, 101, 102, 103]
    draws = seeding.np_random(100)[0]
    for _ in range(lay.horizon):
        venv.step(np.array([4, 4, 4, 0]))
    seeds = [int(s) for s in draws.integers(2**62, size=4)]  # one draw, in slot order
    assert venv.state.seed.tolist() == seeds
    for b, s in enumerate(seeds):  # the batched generator gives generate_map's maps
        m = generate_map(lay, s)
        assert np.array_equal(venv.state.values[b], m.values)
        assert np.array_equal(venv.state.history[b], m.history)
        assert np.array_equal(venv.state.item_cells[b], m.item_cells)
        assert venv.state.start[b] == m.start_cell


def test_vector_env__reset_seeds_and_masks():
    lay = _tiny()
    venv = RecallGridVectorEnv(lay, 3)
    venv.reset(seed=[7, None, 9])
    drawn = int(seeding.np_random(7)[0].integers(2**62))
    assert venv.state.seed.tolist() == [7, drawn, 9]
    _, info = venv.reset(seed=40, options={"reset_mask": np.array([True, False, True])})
    assert venv.state.seed.tolist() == [40, drawn, 42]
    assert info["map_seed"].tolist() == [40, 0, 42] and info["_map_seed"].tolist() == [1, 0, 1]
    for bad, err in [
        ([True, False, True], TypeError),
        (np.array([True, False]), ValueError),
        (np.array([1, 0, 1]), TypeError),
        (np.zeros(3, bool), ValueError),
    ]:
        with pytest.raises(err, match="reset_mask"):
            venv.reset(options={"reset_mask": bad})
    with pytest.raises(ValueError, match="expected 3 seeds"):
        venv.reset(seed=[1, 2])
    with pytest.raises(RuntimeError, match="reset"):
        RecallGridVectorEnv(lay, 2).reset(options={"reset_mask": np.ones(2, bool)})


@pytest.mark.parametrize(
    "given", [AutoresetMode.SAME_STEP, "SAME_STEP", "SameStep"], ids=["enum", "name", "value"]
)
def test_vector_env__autoreset_mode_accepts_the_enum_its_name_or_value(given):
    venv = gym.make_vec(
        "RecallGrid/Cross-v0", 2, vectorization_mode="vector_entry_point", autoreset_mode=given
    )
    assert venv.unwrapped.autoreset_mode is AutoresetMode.SAME_STEP
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert RecallGridVectorEnv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    with pytest.raises(ValueError, match="autoreset_mode"):
        RecallGridVectorEnv("cross", 2, autoreset_mode="sometimes")


def test_vector_env__make_vec_defaults_to_next_step():
    venv = gym.make_vec("RecallGrid/Cross-v0", 2, vectorization_mode="vector_entry_point")
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


# --- gymnasium's vector wrappers --------------------------------------------------------------

_FLAT = lambda env: vw.FlattenObservation(env)  # noqa: E731
_WRAPPERS = {
    "VectorizeTransformObservation": lambda env: vw.VectorizeTransformObservation(
        env, gym.wrappers.FlattenObservation
    ),
    "VectorizeTransformAction": lambda env: vw.VectorizeTransformAction(
        env, gym.wrappers.TransformAction, func=lambda a: a, action_space=env.single_action_space
    ),
    "VectorizeTransformReward": lambda env: vw.VectorizeTransformReward(
        env, gym.wrappers.TransformReward, func=lambda r: 2 * r
    ),
    "DictInfoToList": vw.DictInfoToList,
    "TransformObservation": lambda env: vw.TransformObservation(
        env, lambda o: {**o, "steps": o["steps"] + 0}
    ),
    "FilterObservation": lambda env: vw.FilterObservation(env, ["position", "items_present"]),
    "FlattenObservation": _FLAT,
    "ReshapeObservation": lambda env: vw.ReshapeObservation(
        _FLAT(env), (gym.spaces.flatdim(env.single_observation_space), 1)
    ),
    "RescaleObservation": lambda env: vw.RescaleObservation(
        vw.DtypeObservation(_FLAT(env), np.float64), -1.0, 1.0
    ),
    "DtypeObservation": lambda env: vw.DtypeObservation(_FLAT(env), np.float32),
    "NormalizeObservation": lambda env: vw.NormalizeObservation(_FLAT(env)),
    "TransformAction": lambda env: vw.TransformAction(env, lambda a: a),
    "TransformReward": lambda env: vw.TransformReward(env, lambda r: r + 1),
    "ClipReward": lambda env: vw.ClipReward(env, -0.25, 1.0),
    "NormalizeReward": vw.NormalizeReward,
    "RecordEpisodeStatistics": vw.RecordEpisodeStatistics,
    "HumanRendering": None,  # built below: needs an rgb_array env
}
_OBS_WRAPPERS = {
    "VectorizeTransformObservation",
    "TransformObservation",
    "FilterObservation",
    "FlattenObservation",
    "ReshapeObservation",
    "RescaleObservation",
    "DtypeObservation",
    "NormalizeObservation",
}
# gymnasium's observation wrappers refuse SAME_STEP (its final_obs would go untransformed), and
# NormalizeObservation refuses DISABLED too.
_REFUSED = {(name, AutoresetMode.SAME_STEP) for name in _OBS_WRAPPERS} | {
    ("NormalizeObservation", AutoresetMode.DISABLED)
}
_NOT_APPLICABLE = {
    "GrayscaleObservation": "image wrapper: needs (H, W, 3) uint8 Box observations",
    "ResizeObservation": "image wrapper: needs (H, W[, C]) Box observations",
    "ClipAction": "Box actions only; the actions are Discrete",
    "RescaleAction": "Box actions only; the actions are Discrete",
    "RecordVideo": "writes video files through moviepy, which is not installed",
    "ArrayConversion": "converts to another array framework (array-api-compat); numpy env",
    "JaxToNumpy": "jax env to numpy: the env is numpy already",
    "JaxToTorch": "jax env to torch: the env is numpy",
    "NumpyToTorch": "numpy to torch: torch is an optional extra (tested with the baselines)",
}


def test_vector_wrappers__every_name_in_all_is_tested_or_skipped_with_a_reason():
    assert set(vw.__all__) == set(_WRAPPERS) | set(_NOT_APPLICABLE)
    assert not set(_WRAPPERS) & set(_NOT_APPLICABLE)


@pytest.mark.filterwarnings("ignore:.*precision lowered by casting")  # DtypeObservation
@pytest.mark.parametrize("mode", MODES, ids=[m.name for m in MODES])
@pytest.mark.parametrize("name", sorted(_WRAPPERS))
def test_vector_wrappers__each_applicable_wrapper_runs_whole_episodes(name, mode, monkeypatch):
    lay = _tiny()
    render = "rgb_array" if name == "HumanRendering" else None
    base = RecallGridVectorEnv(lay, 4, render_mode=render, autoreset_mode=mode)
    if (name, mode) in _REFUSED:  # gymnasium reads the mode from metadata and refuses it
        with pytest.raises(ValueError, match="autoreset_mode"):
            _WRAPPERS[name](base)
        return
    if name == "HumanRendering":
        for module in ("pygame", "cv2"):
            pytest.importorskip(module, reason="HumanRendering tiles with cv2, draws with pygame")
        monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # no display needed
        env = vw.HumanRendering(base)
    else:
        env = _WRAPPERS[name](base)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    ends = 0
    for _ in range(3 * lay.horizon):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and reward.shape == (4,)
        done = np.asarray(terminated) | np.asarray(truncated)
        ends += int(done.sum())
        if mode is AutoresetMode.DISABLED and done.any():
            env.reset(options={"reset_mask": done})
    assert ends >= 8  # every slot ended at least twice: autoresets happened
    env.close()


# --- gymnasium's checks -----------------------------------------------------------------------


@pytest.mark.parametrize("mode", MODES, ids=[m.name for m in MODES])
def test_vector_env__gymnasium_checks_pass(mode):
    # check_returned_data_not_reused is the env checker's one check written for vector envs too
    # (it names SAME_STEP); it tests `terminated or truncated`, so one env.
    venv = RecallGridVectorEnv("cross", 1, autoreset_mode=mode)
    check_returned_data_not_reused(venv)
    check_space_limit(venv.single_observation_space, "observation")
    check_space_limit(venv.single_action_space, "action")
    venv = RecallGridVectorEnv("cross", 3, autoreset_mode=mode)
    venv.action_space.seed(0)
    runs = []
    for _ in range(2):  # determinism: the same seed and actions, the same data
        out = [venv.reset(seed=4)]
        actions = np.random.default_rng(0).integers(0, 5, (170, 3))
        for a in actions:
            out.append(venv.step(a))
            if mode is AutoresetMode.DISABLED and (out[-1][2] | out[-1][3]).any():
                out.append(venv.reset(options={"reset_mask": out[-1][2] | out[-1][3]}))
        runs.append(out)
    assert data_equivalence(runs[0], runs[1], exact=True)


# --- registration -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(benchmark.ENV_LAYOUTS))
def test_registry__max_episode_steps_is_the_layout_horizon(name):
    env_id = f"RecallGrid/{name}-v0"
    horizon = load_layout(benchmark.ENV_LAYOUTS[name]).horizon
    assert gym.spec(env_id).max_episode_steps == horizon
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == horizon
    assert isinstance(env, gym.wrappers.TimeLimit)  # what gym.make wraps: one TimeLimit
    assert not isinstance(env.env, gym.wrappers.TimeLimit)
    venv = gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point")
    assert venv.spec.max_episode_steps == horizon
    with pytest.raises(ValueError, match="horizon"):
        gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", max_episode_steps=5)


def test_registry__time_limit_changes_nothing_on_whole_episodes():
    made, bare = gym.make("RecallGrid/Maze-v0"), RecallGridEnv("maze")
    rng = np.random.default_rng(2)
    for episode in range(3):
        _assert_same(made.reset(seed=episode), bare.reset(seed=episode), "reset")
        for _ in range(bare.layout.horizon):
            a = int(rng.integers(5))
            out, ref = made.step(a), bare.step(a)
            _assert_same(out, ref, "step")
            if ref[2] or ref[3]:
                break
        assert ref[3]  # truncated at the horizon by the env and TimeLimit together
