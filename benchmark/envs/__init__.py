"""The gymnasium face: the single env, the vector env over the batched core, their ids, and
rendering (text and RGB)."""

from __future__ import annotations

from benchmark.envs.env import RecallGridEnv, check_action
from benchmark.envs.registration import ENV_LAYOUTS, env_id, register_envs
from benchmark.envs.vector import RecallGridVectorEnv

__all__ = [
    "ENV_LAYOUTS",
    "RecallGridEnv",
    "RecallGridVectorEnv",
    "check_action",
    "env_id",
    "register_envs",
]
