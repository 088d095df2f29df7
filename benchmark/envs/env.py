"""The single-episode gymnasium environment: a batch of one over :mod:`benchmark.core.rules`."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from benchmark.constants import ITEM_TYPES, NUM_ACTIONS
from benchmark.core.interface import check_action
from benchmark.core.observation import SlotObserver, observation_space
from benchmark.core.rules import SEED_LIMIT, State, reset_slots, single_state, single_stepper
from benchmark.envs.render import render_ansi, render_rgb
from benchmark.maps.generator import Map, generate_map
from benchmark.maps.layouts import Layout, load_layout

_INT64 = np.int64  # what Discrete.sample() returns
_SLOT_0 = (0,)


class ResetNeeded(gym.error.ResetNeeded, RuntimeError):
    """``step()`` or ``render()`` before ``reset()``: the env enforces the order itself."""


class RecallGridEnv(gym.Env):
    """
    ## Description
    A gridworld where the agent collects items of five types (apple, banana, carrot, cherry,
    grape) until its inventory reaches the goal score (100), in as few steps as possible. Each
    type has a visible history of past values and a hidden current value, drawn on reset from one
    of four processes (pure normal, progressive normal, geometric Brownian motion, Merton jump
    diffusion). Picking up one item of a type reveals the value of every item of that type.
    *Recall* sends the agent back to its start: all collected items return to their cells and the
    inventory to 0, while the step counter and the revealed values stay. The task of the paper
    "Exploration in a Reward Uncertain Environment" (section 3.1).

    ## Action Space
    ``Discrete(5)``: 0 up, 1 down, 2 left, 3 right (walls and the border block a move; the agent
    stays and the step counts), 4 recall.

    ## Observation Space
    A ``Dict`` of exactly what the agent may know (``N`` items, ``T = 5`` types, history ``H``):
    ``position`` and ``start`` (row, col); ``walls`` (rows, cols); ``item_positions`` (N, 2);
    ``item_types`` (N,); ``items_present`` (N,); ``known_types`` (T,); ``known_values`` (T,) with
    0 where unknown; ``history`` (T, H), oldest first; ``inventory``, ``goal``, ``steps`` (1,).
    An unrevealed current value never appears. ``FlattenObservation`` gives a flat vector.

    ## Starting State
    The map of the reset's seed (see :func:`benchmark.maps.generator.generate_map`): a fixed or
    random start as the layout says, items on their cells, nothing known, inventory 0.

    ## Rewards
    Per step: -1 for a recall; +1 for picking up an item of an undiscovered type; +0.1 for an
    item of a discovered type; -0.5 otherwise. The step that reaches the goal score pays +10
    alone from -v1 on (the paper's list); -v0 pays +10 on top of that pickup's +1 or +0.1.

    ## Episode End
    Terminated when the inventory reaches the goal score. Truncated at the layout's horizon.

    ## Information
    ``info``: ``inventory``, ``revealed`` (names of known types), ``recalls``, ``steps``,
    ``map_seed``, ``picked`` (item index picked up this step, -1 for none), ``is_success``.

    ## Arguments
    ``layout``: a built-in layout key (``"cross"`` is -v0, ``"cross-v1"`` the calibrated
    version) or a path to a layout file (default ``"maze"``);
    ``render_mode``: ``"ansi"`` or ``"rgb_array"``. ``reset(seed=s)`` plays the map of seed
    ``s``; ``reset(options={"map": m})`` plays a given :class:`benchmark.maps.generator.Map`;
    ``reset()`` draws the next map seed from the env's generator.

    ## Version History
    - v0: initial release.
    - v1: calibrated to the paper's own numbers (``scripts/calibrate_v1.py``): the goal step
      pays +10 alone; narrower item values per layout (and Maze's items on other fixed cells),
      fitted so that greedy's speed and rewards on the 160 evaluation maps fall within the
      sampling error of the paper's greedy figures; each layout's evaluation set draws from a
      seed stream of its own (in v0, Maze and No Walls drew the same values at every index).
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 8}

    def __init__(self, layout: str | Layout = "maze", render_mode: str | None = None) -> None:
        self.layout = layout if isinstance(layout, Layout) else load_layout(layout)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.observation_space = observation_space(self.layout)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._goal = float(self.layout.goal_score)
        self._state: State | None = None
        self._map: Map | None = None
        self._observer = SlotObserver(self.layout)
        self._step_slot: Callable[[int], tuple] | None = None  # bound to self._state
        self._revealed: list[str] = []
        self._map_seed = -1

    _state_lent = True  # env.state was handed out since the last reset (class default: pickles)

    @property
    def state(self) -> State:
        """The batch-of-one core state (hidden values included: not for policies)."""
        if self._state is None:
            raise ResetNeeded("call reset() before using the environment")
        self._state_lent = True  # the caller may keep it: the next episode gets a fresh one
        return self._state

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is not None and seed >= SEED_LIMIT:  # refused before it reseeds anything
            raise ValueError(f"seed {seed} does not fit the state's int64 (seeds < 2**63)")
        super().reset(seed=seed)
        options = options or {}
        if "map" in options:
            m = options["map"]
        else:
            map_seed = seed if seed is not None else int(self.np_random.integers(2**62))
            m = generate_map(self.layout, map_seed)
        if self._state is None or self._state_lent:
            # A fresh state: a caller may keep the last episode's ``env.state``.
            self._state = single_state(self.layout, m)
            self._step_slot = single_stepper(self._state, self._observer.record)
            self._state_lent = False
        else:  # a state nobody else has seen: started over in place, its stepper still bound
            reset_slots(self._state, _SLOT_0, (m,))
        self._map, self._map_seed = m, int(m.seed)
        obs = self._observer.reset(self._state, 0)
        self._revealed = []
        info = {
            "inventory": 0.0,
            "revealed": [],
            "recalls": 0,
            "map_seed": self._map_seed,
            "is_success": self._goal <= 0.0,
            "steps": 0,
            "picked": -1,
        }
        return obs, info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        t = type(action)
        if t is not _INT64 and (t is not int or not 0 <= action < NUM_ACTIONS):
            action = check_action(action)
        step_slot = self._step_slot
        if step_slot is None:
            raise ResetNeeded("call reset() before step()")
        status, reward, terminated, truncated, picked, revealed, steps, recalls, inventory = (
            step_slot(action)
        )
        if status:
            if status == 2:
                raise RuntimeError("the episode has ended: call reset() before step()")
            check_action(action)  # out of range: raises ValueError
        if revealed:
            known = self._state.known[0]  # type: ignore[union-attr]
            self._revealed = [ITEM_TYPES[k] for k in range(len(known)) if known[k]]
        obs = self._observer.observe()  # the step updated its record
        info = {
            "inventory": inventory,
            "revealed": self._revealed.copy(),
            "recalls": recalls,
            "map_seed": self._map_seed,
            "is_success": inventory >= self._goal,
            "steps": steps,
            "picked": picked,
        }
        return obs, reward, terminated, truncated, info

    def __copy__(self) -> RecallGridEnv:
        """An env of its own that goes on with the same episode: the state, the observation and
        the generator are copied (a shared state would soon disagree with one of the two
        observations), the immutable layout is shared."""
        return copy.deepcopy(self, {id(self.layout): self.layout})

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d["_step_slot"] = None  # a compiled entry point: rebound on unpickling
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        if self._state is not None:
            self._step_slot = single_stepper(self._state, self._observer.record)

    def render(self) -> str | np.ndarray | None:
        if self.render_mode == "ansi":
            return render_ansi(self.state)
        if self.render_mode == "rgb_array":
            return render_rgb(self.state)
        return None
