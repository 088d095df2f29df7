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
from benchmark.maps.generator import draw_maps
from benchmark.maps.layouts import Layout, load_layout


def _autoreset_mode(mode: str | AutoresetMode) -> AutoresetMode:
    """``mode`` as an :class:`AutoresetMode`: the enum, its value (``"NextStep"``) or its name
    (``"NEXT_STEP"``)."""
    if isinstance(mode, AutoresetMode):
        return mode
    for m in AutoresetMode:
        if mode in (m.value, m.name):
            return m
    raise ValueError(
        f"autoreset_mode must be one of {[m.name for m in AutoresetMode]} "
        f"(or {[m.value for m in AutoresetMode]}), got {mode!r}"
    )


class RecallGridVectorEnv(VectorEnv):
    """``num_envs`` RecallGrid episodes of one layout, stepped by one call to the core.

    Autoreset follows gymnasium's :class:`~gymnasium.vector.AutoresetMode`
    (``metadata["autoreset_mode"]``), as :class:`gymnasium.vector.SyncVectorEnv` does it:

    - ``NEXT_STEP`` (default): a slot whose episode ended is reset by the next ``step``, which
      ignores its action and returns the new episode's first observation and reset info, reward
      0, terminated and truncated False.
    - ``SAME_STEP``: a slot is reset in the step that ends its episode; that step returns the new
      episode's first observation and reset info, the last observation and info going to
      ``info["final_obs"]`` (an object array of dicts) and ``info["final_info"]`` (a dict of
      arrays), masked by ``info["_final_obs"]`` / ``info["_final_info"]``.
    - ``DISABLED``: ended slots stay ended until ``reset(options={"reset_mask": mask})`` resets
      the slots of ``mask``; stepping a batch with an ended slot raises ``RuntimeError``.

    ``reset(seed=s)`` plays maps ``s, s + 1, ...`` (``seed=[s0, s1, ...]`` one each, ``None``
    entries drawn); a reset without a seed and every autoreset draw the new maps' seeds from the
    env's generator, in slot order.

    ``info`` holds, per slot, ``inventory``, ``recalls``, ``steps``, ``map_seed``, ``is_success``,
    ``picked`` (item index picked up this step, -1 for none) and ``revealed`` (the step revealed a
    type), each with its ``_key`` mask as gymnasium's vector envs give it (all True, but for the
    slots of a ``reset_mask`` reset and in ``final_info``; the other slots hold zeros). See
    :class:`benchmark.envs.env.RecallGridEnv` for the rules.
    """

    metadata = {
        "render_modes": ["ansi", "rgb_array"],
        "render_fps": RecallGridEnv.metadata["render_fps"],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        layout: str | Layout = "maze",
        num_envs: int = 1,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.layout = layout if isinstance(layout, Layout) else load_layout(layout)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        # make_vec passes the registered limit; the layout's horizon is the only one the rules know.
        if max_episode_steps is not None and max_episode_steps != self.layout.horizon:
            raise ValueError(
                f"max_episode_steps={max_episode_steps} differs from the horizon of layout "
                f"{self.layout.name!r} ({self.layout.horizon}), which ends every episode"
            )
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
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

    def _next_seeds(self, k: int) -> np.ndarray:
        """(k,) int64: the next ``k`` map seeds from the env's generator."""
        return self.np_random.integers(2**62, size=k)

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        mask = (options or {}).get("reset_mask")
        if mask is not None:
            self._check_reset_mask(mask)
            if self._state is None:
                raise RuntimeError("call reset() without a reset_mask before a partial reset")
        if isinstance(seed, int):
            seeds: list[int | None] = [seed + i for i in range(self.num_envs)]
            super().reset(seed=seed)
        elif seed is not None:
            if len(seed) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seed)}")
            seeds = [None if s is None else int(s) for s in seed]
            super().reset(seed=seeds[0])
        else:
            seeds = [None] * self.num_envs
            super().reset()
        slots = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        chosen = [seeds[i] for i in slots]
        drawn = iter(self._next_seeds(sum(s is None for s in chosen)).tolist())
        # The maps as arrays (no Map objects), which reset their slots a numpy operation a field.
        maps = draw_maps(self.layout, [next(drawn) if s is None else s for s in chosen])
        if mask is None:
            self._state = init_state(self.layout, maps)
        else:
            reset_slots(self.state, slots, maps)
        none = np.full(self.num_envs, -1, np.int64)
        return observe(self.state), self._info(none, np.zeros(self.num_envs, bool), mask)

    def _check_reset_mask(self, mask: Any) -> None:
        # The checks and messages of gymnasium's SyncVectorEnv.
        if not isinstance(mask, np.ndarray):
            raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
        if mask.shape != (self.num_envs,):
            raise ValueError(
                f"`options['reset_mask']` must have shape `({self.num_envs},)`, got {mask.shape}"
            )
        if mask.dtype != np.bool_:
            raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, got {mask.dtype}")
        if not mask.any():
            raise ValueError(
                "`options['reset_mask']` must contain a boolean array with at least one True "
                f"value, got reset_mask={mask}"
            )

    def step(
        self, actions: Any
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        state = self.state
        actions = np.asarray(actions)
        if actions.dtype.kind not in "iu":
            raise ValueError(
                f"actions must be integers in 0-{NUM_ACTIONS - 1}, got {actions.dtype}"
            )
        mode = self.autoreset_mode
        waiting = np.flatnonzero(state.done)  # episodes that ended in an earlier step
        if len(waiting) and mode is AutoresetMode.DISABLED:
            raise RuntimeError(
                f"slots {waiting.tolist()} have ended: reset them with "
                "reset(options={'reset_mask': mask}) before step()"
            )
        # An ended slot is left as it is by the core (reward 0, its action unread), so the
        # NEXT_STEP slots waiting for their reset are stepped with the others, then reset.
        t = step(state, actions.reshape(self.num_envs))
        picked, revealed = t["picked"].copy(), t["revealed"].copy()
        info: dict[str, Any] = {}
        if mode is AutoresetMode.SAME_STEP:
            ended = np.flatnonzero(t["terminated"] | t["truncated"])
            if len(ended):
                mask = np.zeros(self.num_envs, bool)
                mask[ended] = True
                final_obs = observe(state, ended)
                info["final_obs"] = np.full(self.num_envs, None, dtype=object)
                for j, slot in enumerate(ended.tolist()):
                    info["final_obs"][slot] = {k: v[j] for k, v in final_obs.items()}
                info["_final_obs"] = mask.copy()
                info["final_info"] = self._info(picked, revealed, mask)
                info["_final_info"] = mask
                self._autoreset(ended)
                picked[ended], revealed[ended] = -1, False
        elif mode is AutoresetMode.NEXT_STEP and len(waiting):
            self._autoreset(waiting)
        info.update(self._info(picked, revealed))
        return (
            observe(state),
            t["reward"].copy(),
            t["terminated"].copy(),
            t["truncated"].copy(),
            info,
        )

    def _autoreset(self, slots: np.ndarray) -> None:
        """New episodes in ``slots`` on maps seeded from the env's generator, in slot order."""
        reset_slots(self.state, slots, draw_maps(self.layout, self._next_seeds(len(slots))))

    def _info(
        self, picked: np.ndarray, revealed: np.ndarray, mask: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """Every key with its ``_key`` mask, as gymnasium's ``VectorEnv._add_info`` builds them:
        the slots outside ``mask`` (if given) hold zeros and are False in the masks."""
        s = self.state
        values = {
            "inventory": s.inventory.copy(),
            "recalls": s.recalls.copy(),
            "steps": s.steps.copy(),
            "map_seed": s.seed.copy(),
            "is_success": s.inventory >= self.layout.goal_score,
            "picked": picked,
            "revealed": revealed,
        }
        info: dict[str, np.ndarray] = {}
        for key, value in values.items():
            if mask is None:
                info[key], info[f"_{key}"] = value, np.ones(self.num_envs, bool)
            else:
                info[key], info[f"_{key}"] = (
                    np.where(mask, value, 0).astype(value.dtype),
                    mask.copy(),
                )
        return info

    def render(self) -> tuple[Any, ...] | None:
        if self.render_mode == "ansi":
            return tuple(render_ansi(self.state, b) for b in range(self.num_envs))
        if self.render_mode == "rgb_array":
            return tuple(render_rgb(self.state, b) for b in range(self.num_envs))
        return None


__all__ = ["RecallGridEnv", "RecallGridVectorEnv"]
