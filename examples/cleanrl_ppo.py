"""CleanRL-style single-file PPO on the RecallGrid vector env (``RecallGrid/Cross-v0``).

Shows how to train against ``gym.make_vec(..., vectorization_mode="vector_entry_point")``, the
batched core behind a gymnasium ``VectorEnv``, with its default ``NEXT_STEP`` autoreset: the
step after an episode ends only resets that slot (its action is ignored, reward 0), so that
transition is masked out of the losses, and a truncated episode bootstraps from its real last
observation. Metrics are printed under CleanRL's names (``charts/episodic_return``,
``charts/SPS``, ``losses/value_loss``, ...). Every flag is a documented field of ``Args``
(``--help`` lists them; needs ``tyro``, in the ``baselines`` extra):

    python examples/cleanrl_ppo.py --total-timesteps 500000 --num-envs 64
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import tyro
from torch import nn
from torch.distributions import Categorical

import benchmark  # noqa: F401  (registers the RecallGrid/... ids)


@dataclass
class Args:
    env_id: str = "RecallGrid/Cross-v0"
    """the gymnasium id of the environment"""
    total_timesteps: int = 500_000
    """total environment steps, summed over the vector env's slots"""
    num_envs: int = 64
    """slots of the vector env, stepped together by the batched core"""
    num_steps: int = 128
    """steps per slot in each rollout"""
    learning_rate: float = 2.5e-4
    """Adam's learning rate, annealed linearly to 0"""
    gamma: float = 0.99
    """the discount factor"""
    gae_lambda: float = 0.95
    """the lambda of generalised advantage estimation"""
    num_minibatches: int = 4
    """minibatches per epoch"""
    update_epochs: int = 4
    """epochs over each rollout"""
    clip_coef: float = 0.2
    """the surrogate clipping coefficient"""
    ent_coef: float = 0.01
    """the entropy bonus coefficient"""
    vf_coef: float = 0.5
    """the value loss coefficient"""
    max_grad_norm: float = 0.5
    """the gradient norm clip"""
    seed: int = 0
    """seed of the maps, torch and the action sampling"""
    log_every: int = 1
    """print the metrics every this many updates"""


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(torch.abs(x))


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias: float = 0.0) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim: int, n_actions: int) -> None:
        super().__init__()

        def body() -> nn.Sequential:
            return nn.Sequential(
                layer_init(nn.Linear(obs_dim, 128)),
                nn.Tanh(),
                layer_init(nn.Linear(128, 128)),
                nn.Tanh(),
            )

        self.critic = nn.Sequential(body(), layer_init(nn.Linear(128, 1), std=1.0))
        self.actor = nn.Sequential(body(), layer_init(nn.Linear(128, n_actions), std=0.01))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(symlog(x))

    def get_action_and_value(
        self, x: torch.Tensor, action: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = symlog(x)
        probs = Categorical(logits=self.actor(x))
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action), probs.entropy(), self.critic(x)


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Train; returns the last update's metrics (``losses/*``; ``charts/episodic_*`` over the
    last rollout in which episodes ended, ``charts/episodes`` the count so far)."""
    args = tyro.cli(Args, args=argv)
    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = max(1, args.total_timesteps // batch_size)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)

    envs = gym.make_vec(
        args.env_id, num_envs=args.num_envs, vectorization_mode="vector_entry_point"
    )
    envs = gym.wrappers.vector.FlattenObservation(envs)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    agent = Agent(obs_dim, int(envs.single_action_space.n))
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    shape = (args.num_steps, args.num_envs)
    obs = torch.zeros((*shape, obs_dim))
    actions = torch.zeros(shape, dtype=torch.long)
    logprobs, rewards, values = torch.zeros(shape), torch.zeros(shape), torch.zeros(shape)
    terminations, dones, valid = torch.zeros(shape), torch.zeros(shape), torch.zeros(shape)

    global_step, start = 0, time.time()
    next_obs_np, _ = envs.reset(seed=args.seed)
    next_obs = torch.as_tensor(next_obs_np, dtype=torch.float32)
    # True where the last step ended an episode: the next step only resets that slot.
    autoreset = torch.zeros(args.num_envs, dtype=torch.bool)
    metrics: dict[str, float] = {}
    episode_metrics: dict[str, float] = {}
    returns, lengths, successes, episodes = [], [], [], 0
    for iteration in range(1, num_iterations + 1):
        for g in optimizer.param_groups:
            g["lr"] = (1.0 - (iteration - 1.0) / num_iterations) * args.learning_rate
        for step in range(args.num_steps):
            global_step += args.num_envs
            obs[step] = next_obs
            valid[step] = (~autoreset).float()
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            actions[step], logprobs[step], values[step] = action, logprob, value.flatten()
            next_obs_np, reward, term, trunc, info = envs.step(action.numpy())
            next_obs = torch.as_tensor(next_obs_np, dtype=torch.float32)
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
            terminations[step] = torch.as_tensor(term, dtype=torch.float32)
            autoreset = torch.as_tensor(np.logical_or(term, trunc))
            dones[step] = autoreset.float()
            if "episode" in info:
                ended = info["_episode"]
                returns += info["episode"]["r"][ended].tolist()
                lengths += info["episode"]["l"][ended].tolist()
                successes += info["is_success"][ended].tolist()

        with torch.no_grad():
            # A slot's next observation after a terminal step is its final one: the value of a
            # truncated episode's last state bootstraps from it; a terminated one's does not.
            next_value = agent.get_value(next_obs).flatten()
            advantages = torch.zeros(shape)
            lastgaelam = torch.zeros(args.num_envs)
            for t in reversed(range(args.num_steps)):
                nextvalues = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * (1.0 - terminations[t]) - values[t]
                lastgaelam = delta + args.gamma * args.gae_lambda * (1.0 - dones[t]) * lastgaelam
                advantages[t] = lastgaelam
            returns_t = advantages + values

        b_obs, b_actions = obs.reshape(-1, obs_dim), actions.reshape(-1)
        b_logprobs, b_advantages = logprobs.reshape(-1), advantages.reshape(-1)
        b_returns, b_values, b_valid = returns_t.reshape(-1), values.reshape(-1), valid.reshape(-1)
        clipfracs = []
        for _ in range(args.update_epochs):
            perm = torch.randperm(batch_size)
            for first in range(0, batch_size, minibatch_size):
                mb = perm[first : first + minibatch_size]
                w = b_valid[mb]
                n = w.sum().clamp(min=1.0)
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                    b_obs[mb], b_actions[mb]
                )
                logratio = newlogprob - b_logprobs[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = (((ratio - 1) - logratio) * w).sum() / n
                    clipfracs.append(float((((ratio - 1.0).abs() > args.clip_coef) * w).sum() / n))
                adv = b_advantages[mb]
                mean = (adv * w).sum() / n
                std = (((adv - mean) ** 2 * w).sum() / n).sqrt()
                adv = (adv - mean) / (std + 1e-8)
                pg_loss1 = -adv * ratio
                pg_loss2 = -adv * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)
                pg_loss = (torch.max(pg_loss1, pg_loss2) * w).sum() / n
                v_loss = 0.5 * (((newvalue.flatten() - b_returns[mb]) ** 2) * w).sum() / n
                entropy_loss = (entropy * w).sum() / n
                loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

        y_pred, y_true = b_values.numpy(), b_returns.numpy()
        var_y = np.var(y_true)
        metrics = {
            "charts/learning_rate": optimizer.param_groups[0]["lr"],
            "charts/SPS": global_step / (time.time() - start),
            "losses/value_loss": v_loss.item(),
            "losses/policy_loss": pg_loss.item(),
            "losses/entropy": entropy_loss.item(),
            "losses/approx_kl": approx_kl.item(),
            "losses/clipfrac": float(np.mean(clipfracs)),
            "losses/explained_variance": float(
                np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y
            ),
        }
        if returns:  # the episodes that ended in this rollout (else the last ones seen)
            episodes += len(returns)
            episode_metrics = {
                "charts/episodic_return": float(np.mean(returns)),
                "charts/episodic_length": float(np.mean(lengths)),
                "charts/success_rate": float(np.mean(successes)),
                "charts/episodes": float(episodes),
            }
            returns, lengths, successes = [], [], []
        metrics.update(episode_metrics)
        if iteration % args.log_every == 0 or iteration == num_iterations:
            shown = " ".join(f"{k}={v:.4g}" for k, v in metrics.items())
            print(f"global_step={global_step} {shown}", flush=True)
    envs.close()
    return metrics


if __name__ == "__main__":
    main()
