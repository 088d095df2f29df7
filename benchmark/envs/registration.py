"""Every gymnasium id of RecallGrid, registered in one place."""

from __future__ import annotations

import gymnasium as gym

from benchmark.maps.layouts import load_layout

# id name -> built-in layout name
ENV_LAYOUTS = {
    "Maze": "maze",
    "NoWalls": "no_walls",
    "Cross": "cross",
    "UnbalancedCross": "unbalanced_cross",
}
VERSION = 0


def env_id(layout: str) -> str:
    """The gymnasium id of a built-in layout, e.g. ``RecallGrid/Maze-v0`` for ``maze``."""
    for name, lay in ENV_LAYOUTS.items():
        if lay == layout:
            return f"RecallGrid/{name}-v{VERSION}"
    raise ValueError(
        f"no gymnasium id for layout {layout!r}: expected one of {list(ENV_LAYOUTS.values())}"
    )


def register_envs() -> None:
    """Register ``RecallGrid/<Layout>-v0`` for the four built-in layouts (idempotent).

    ``max_episode_steps`` is the layout's horizon, which the env enforces itself: the
    ``TimeLimit`` that ``gym.make`` then adds truncates at the same step as the env (it also sets
    ``truncated`` on an episode that reaches the goal on exactly its last step, as gymnasium's
    ``TimeLimit`` always does); ``gym.make(..., max_episode_steps=-1)`` leaves it out.
    ``gym.make_vec`` passes it to the vector env, which accepts only the horizon.
    """
    for name, layout in ENV_LAYOUTS.items():
        id_ = f"RecallGrid/{name}-v{VERSION}"
        if id_ in gym.registry:
            continue
        gym.register(
            id=id_,
            entry_point="benchmark.envs.env:RecallGridEnv",
            vector_entry_point="benchmark.envs.vector:RecallGridVectorEnv",
            kwargs={"layout": layout},
            max_episode_steps=load_layout(layout).horizon,
        )
