"""Every gymnasium id of RecallGrid, registered in one place."""

from __future__ import annotations

import gymnasium as gym

from benchmark.maps.layouts import VERSIONS, builtin_key, layout_key, load_layout

# id name -> built-in layout name; each registered in every version, RecallGrid/<Name>-v<N>
ENV_LAYOUTS = {
    "Maze": "maze",
    "NoWalls": "no_walls",
    "Cross": "cross",
    "UnbalancedCross": "unbalanced_cross",
}


def env_id(layout: str) -> str:
    """The gymnasium id of a built-in layout key, e.g. ``RecallGrid/Maze-v0`` for ``maze`` and
    ``RecallGrid/Maze-v1`` for ``maze-v1``."""
    key = builtin_key(layout)
    for name, lay in ENV_LAYOUTS.items():
        for version in VERSIONS:
            if key == layout_key(lay, version):
                return f"RecallGrid/{name}-v{version}"
    raise ValueError(
        f"no gymnasium id for layout {layout!r}: expected one of {list(ENV_LAYOUTS.values())}, "
        "with -v1 for the calibrated version"
    )


def register_envs() -> None:
    """Register ``RecallGrid/<Layout>-v0`` and ``-v1`` for the four built-in layouts
    (idempotent).

    ``max_episode_steps`` is the layout's horizon, which the env enforces itself: the
    ``TimeLimit`` that ``gym.make`` then adds truncates at the same step as the env (it also sets
    ``truncated`` on an episode that reaches the goal on exactly its last step, as gymnasium's
    ``TimeLimit`` always does); ``gym.make(..., max_episode_steps=-1)`` leaves it out.
    ``gym.make_vec`` passes it to the vector env, which accepts only the horizon.
    """
    for name, layout in ENV_LAYOUTS.items():
        for version in VERSIONS:
            id_ = f"RecallGrid/{name}-v{version}"
            if id_ in gym.registry:
                continue
            key = layout_key(layout, version)
            gym.register(
                id=id_,
                entry_point="benchmark.envs.env:RecallGridEnv",
                vector_entry_point="benchmark.envs.vector:RecallGridVectorEnv",
                kwargs={"layout": key},
                max_episode_steps=load_layout(key).horizon,
            )
