"""A gymnasium ``VectorEnv`` over the batched core: many maps of one layout stepped at once."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from benchmark.constants import NUM_ACTIONS
from benchmark.core.observation import observation_space, observe
from benchmark.core.rules import State, init_state, reset_slots, step
from benchmark.envs.env import RecallGridEnv
from benchmark.envs.render import render_ansi, render_rgb
from benchmark.maps.generator import generate_map
from benchmark.maps.layouts import Layout, load_layout


class RecallGridVectorEnv(VectorEnv):
    """``num_envs`` RecallGrid episodes of one layout, stepped by one call to the core.

    Autoreset is same-step: an episode that ends is replaced at once by one on a new map, its
    last observation and info going to ``info["final_obs"]`` / ``info["final_info"]`` (masked by
    ``info["_final_obs"]``). ``reset(seed=s)`` plays maps ``s, s + 1, ...``; later maps take their
    seeds from the env's generator. See :class:`benchmark.envs.env.RecallGridEnv` for the rules.
    """

    metadata = {
        "render_modes": ["ansi", "rgb_array"],
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self, layout: str | Layout = "maze", num_envs: int = 1, render_mode: str | None = None
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.layout = layout if isinstance(layout, Layout) else load_layout(layout)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.single_observation_space = observation_space(self.layout)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = spaces.MultiDiscrete(np.full(num_envs, NUM_ACTIONS))
        self._state: State | None = None

    @property
    def state(self) -> State:
        """The core state (hidden values included: not for policies)."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        return self._state

    def _next_seeds(self, k: int) -> list[int]:
        return [int(s) for s in self.np_random.integers(2**62, size=k)]

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed if isinstance(seed, int) or seed is None else seed[0])
        if isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        elif seed is not None:
            if len(seed) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seed)}")
            seeds = [int(s) for s in seed]
        else:
            seeds = self._next_seeds(self.num_envs)
        self._state = init_state(self.layout, [generate_map(self.layout, s) for s in seeds])
        return observe(self._state), self._info()

    def step(
        self, actions: Any
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        state = self.state
        actions = np.asarray(actions)
        if actions.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be integers in 0-{NUM_ACTIONS - 1}, got {actions.dtype}"
            )
        t = step(state, actions.reshape(self.num_envs))
        ended = np.flatnonzero(state.done)
        info = self._info()
        if len(ended):
            final_obs = observe(state, ended)
            final_info = {k: v[ended] for k, v in info.items()}
            reset_slots(
                state, ended, [generate_map(self.layout, s) for s in self._next_seeds(len(ended))]
            )
            info = self._info()
            mask = np.zeros(self.num_envs, bool)
            mask[ended] = True
            info["final_obs"] = np.full(self.num_envs, None, dtype=object)
            info["final_info"] = np.full(self.num_envs, None, dtype=object)
            for j, slot in enumerate(ended):
                info["final_obs"][slot] = {k: v[j] for k, v in final_obs.items()}
                info["final_info"][slot] = {k: v[j] for k, v in final_info.items()}
            info["_final_obs"] = mask
            info["_final_info"] = mask
        return observe(state), t["reward"], t["terminated"], t["truncated"], info

    def _info(self) -> dict[str, np.ndarray]:
        s = self.state
        return {
            "inventory": s.inventory.copy(),
            "recalls": s.recalls.copy(),
            "steps": s.steps.copy(),
            "map_seed": s.seed.copy(),
            "is_success": s.inventory >= self.layout.goal_score,
        }

    def render(self) -> tuple[Any, ...] | None:
        if self.render_mode == "ansi":
            return tuple(render_ansi(self.state, b) for b in range(self.num_envs))
        if self.render_mode == "rgb_array":
            return tuple(render_rgb(self.state, b) for b in range(self.num_envs))
        return None


__all__ = ["RecallGridEnv", "RecallGridVectorEnv"]
