"""The gymnasium face: the single env, the vector env over the batched core, their ids, and
rendering (text and RGB).

The envs load on first use: registering the ids (on ``import benchmark``) needs gymnasium and
the layouts only, not the compiled core.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from benchmark import lazy_names
from benchmark.envs.registration import ENV_LAYOUTS, env_id, register_envs

if TYPE_CHECKING:
    from benchmark.core.interface import check_action
    from benchmark.envs.env import RecallGridEnv
    from benchmark.envs.vector import RecallGridVectorEnv

_HOME = {
    "RecallGridEnv": "benchmark.envs.env",
    "RecallGridVectorEnv": "benchmark.envs.vector",
    "check_action": "benchmark.core.interface",
}


__getattr__ = lazy_names(__name__, _HOME)


__all__ = [
    "ENV_LAYOUTS",
    "RecallGridEnv",
    "RecallGridVectorEnv",
    "check_action",
    "env_id",
    "register_envs",
]
