"""Stable-Baselines3 PPO trained on ``RecallGrid/Cross-v0``, saved, then scored as a submission.

Shows the whole path of an outside library's agent onto the leaderboard: train on the gymnasium
env (the Dict observation flattened by gymnasium's ``FlattenObservation``, squashed by a symlog
so that histories in the hundreds and positions in units sit on one scale), save the SB3 model,
and hand the scorer ``factory``, the small wrapper that loads the model inside the policy's
sandbox and answers ``act(observation) -> int`` (and ``act_batch`` for lockstep scoring).

Train (writes ``examples/sb3_ppo_cross.zip`` beside this file; needs ``stable-baselines3``,
in the ``dev`` extra):

    python examples/sb3_ppo.py --timesteps 50000

Score it on the Cross evaluation set:

    recallgrid score examples/sb3_ppo.py:factory --layout cross \\
        --policy-arg model_path=sb3_ppo_cross.zip --name sb3-ppo --out runs/sb3-ppo

The scorer runs the policy in a sandbox whose working directory is ``/`` and which reads only
the Python runtime, the installed packages and this file's folder: the model must lie in (or
below) that folder, and a relative ``model_path`` is taken from it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import benchmark  # noqa: F401  (registers the RecallGrid/... ids)

ENV_ID = "RecallGrid/Cross-v0"
HERE = Path(__file__).resolve().parent
DEFAULT_MODEL = HERE / "sb3_ppo_cross.zip"


def symlog(x: np.ndarray) -> np.ndarray:
    """sign(x) log(1 + |x|) as float32: one scale for every observation key, no statistics."""
    return (np.sign(x) * np.log1p(np.abs(x))).astype(np.float32)


def make_env(render_mode: str | None = None) -> gym.Env:
    """The training env: flattened (``gymnasium.spaces.flatten`` order), then symlog."""
    env = gym.wrappers.FlattenObservation(gym.make(ENV_ID, render_mode=render_mode))
    space = gym.spaces.Box(-np.inf, np.inf, env.observation_space.shape, np.float32)
    return gym.wrappers.TransformObservation(env, symlog, space)


class SB3Policy:
    """A saved SB3 model as a RecallGrid policy: observation dict in, action out."""

    def __init__(self, model: Any, space: gym.spaces.Dict) -> None:
        self.model = model
        self.space = space

    def features(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return symlog(gym.spaces.flatten(self.space, observation))

    def act(self, observation: dict[str, np.ndarray]) -> int:
        action, _ = self.model.predict(self.features(observation), deterministic=True)
        return int(action)

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(observations.values())))
        rows = [self.features({k: v[i] for k, v in observations.items()}) for i in range(n)]
        actions, _ = self.model.predict(np.stack(rows), deterministic=True)
        return np.asarray(actions, dtype=np.int64)


def factory(layout: Any, model_path: str = DEFAULT_MODEL.name) -> SB3Policy:
    """The submission: ``recallgrid score examples/sb3_ppo.py:factory --policy-arg
    model_path=...``; a relative ``model_path`` is read from this file's folder."""
    import torch
    from stable_baselines3 import PPO

    from benchmark.core.observation import observation_space

    torch.set_num_threads(1)
    path = Path(model_path)
    path = path if path.is_absolute() else HERE / path
    # SB3's .zip holds cloudpickled entries, so PPO.load unpickles: that is acceptable here
    # because it runs inside the policy's sandboxed process; the scorer itself unpickles nothing.
    model = PPO.load(path, device="cpu")
    return SB3Policy(model, observation_space(layout))


def main(argv: list[str] | None = None) -> Path:
    """Train PPO, save it; returns the saved model's path."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=50_000, help="environment steps")
    parser.add_argument("--n-envs", type=int, default=8, help="envs stepped together")
    parser.add_argument("--n-steps", type=int, default=256, help="rollout steps per env")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_MODEL, help="where to save the model (.zip)"
    )
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    venv = make_vec_env(make_env, n_envs=args.n_envs, seed=args.seed)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=args.n_steps,
        batch_size=min(256, args.n_steps * args.n_envs),
        n_epochs=4,
        gamma=0.99,
        ent_coef=0.01,
        seed=args.seed,
        device="cpu",
        verbose=1,
    )
    model.learn(total_timesteps=args.timesteps)
    out = args.out if args.out.suffix == ".zip" else args.out.with_suffix(".zip")
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    venv.close()
    print(f"saved {out}")
    return out


if __name__ == "__main__":
    main()
