"""RL² (Duan et al., 2016): a recurrent policy trained with PPO over the batched core.

``recallgrid train rl2 --layout L --seed S``. A GRU reads, at every step, the observation's
features, the previous action, the previous step's signal and a first-step flag; its hidden
state is carried through the episode (reset at each episode's start), so that what a pickup
reveals about the hidden values can change what it does next in the same episode: exploration
and exploitation within one episode, the meta-RL reading of this task.

One deviation from the RL² paper, forced by the benchmark's isolation: a submission sees
observations only, never rewards, so the "previous reward" input is the previous step's change
of inventory (divided by the goal score), the part of the reward that carries information about
hidden values; the rest of the reward is a fixed function of the action. Training itself
optimises the environment's reward.

The observation features are the upper policy's (:mod:`baselines.features`) plus, per item,
how each of the four moves changes the shortest-path distance to it (from the observed walls),
and an embedding of the agent's cell.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from baselines import checkpoints
from baselines.features import cells, upper_dim, upper_features
from baselines.loop import Run
from baselines.maps import Validation, training_maps
from baselines.methods import ConfigError, ConfigIO
from benchmark.core.observation import observe
from benchmark.core.rules import State, init_state, reset_slots, step
from benchmark.maps.layouts import Layout, load_layout

ARCHITECTURE = "baselines.rl2"


@dataclass
class RL2Config(ConfigIO):
    """Train the RL² agent (GRU policy, PPO) on one layout with one seed."""

    layout: str = "maze"
    """maze, no_walls, cross or unbalanced_cross."""
    seed: int = 0
    """Seeds torch, sampling and the training maps."""
    out: Path | None = None
    """Checkpoint folder (default: checkpoints/<layout>/rl2/seed<S>)."""
    bc_steps: int = 300
    """Behavioural-cloning steps on the greedy expert's episodes before PPO (0: pure RL²)."""
    bc_episodes: int = 16
    """Expert episodes per behavioural-cloning step (whole sequences)."""
    dataset_episodes: int = 1000
    """Episodes of the greedy expert dataset used for behavioural cloning."""
    iterations: int = 100
    """PPO iterations; each plays ``envs`` x ``rollout`` steps."""
    envs: int = 64
    """Training maps stepped at once through the batched core."""
    rollout: int = 32
    """Steps per environment per iteration (the truncated-BPTT length)."""
    hidden: int = 128
    """GRU width."""
    lr: float = 5e-4
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount per step."""
    lam: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """PPO ratio clip."""
    epochs: int = 3
    """PPO epochs per iteration."""
    minibatches: int = 2
    """Minibatches per epoch (split over environments, sequences kept whole)."""
    entropy: float = 0.01
    """Entropy bonus weight."""
    value: float = 0.5
    """Value loss weight."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this for the value targets (returns of about -80 otherwise)."""
    eval_every: int = 25
    """Iterations between evaluations on the validation maps (training seeds)."""
    eval_maps: int = 64
    """Validation maps per evaluation."""
    checkpoint_every: int = 50
    """Iterations between checkpoints and resume states."""
    resume: bool = False
    """Continue a stopped run from the resume state in ``out``."""
    time_limit_s: float = 900.0
    """Hard cap on wall time (the 15-minute budget): past it the run saves and stops."""

    def validate(self) -> RL2Config:
        """Raise :class:`ConfigError` naming the first bad field; returns self."""
        self.check(
            at_least_1=("envs", "rollout", "hidden", "epochs", "minibatches", "eval_every",
                        "eval_maps", "checkpoint_every", "bc_episodes", "dataset_episodes"),
            non_negative=("iterations", "seed", "bc_steps"),
            positive=("lr", "clip", "time_limit_s", "reward_scale"),
            unit=("gamma", "lam"),
        )  # fmt: skip
        if self.envs % self.minibatches:
            raise ConfigError(
                f"minibatches: must divide envs ({self.envs}), got {self.minibatches}"
            )
        return self

    @property
    def folder(self) -> Path:
        return self.out or Path("checkpoints") / self.layout / "rl2" / f"seed{self.seed}"


def step_features(layout: Layout, obs: dict[str, np.ndarray]) -> np.ndarray:
    """(B, F) float32: the upper features plus, per item and move, the change of distance."""
    board = layout.board
    pos = cells(obs["position"], board.cols)
    item = cells(obs["item_positions"], board.cols)
    here = board.dist[pos[:, None], item]  # (B, N)
    after = board.dist[board.move[pos][:, :, None], item[:, None, :]]  # (B, 4, N)
    delta = (after - here[:, None, :]).reshape(len(pos), -1).astype(np.float32)
    return np.concatenate([upper_features(layout, obs), delta], axis=1)


def feature_dim(layout: Layout) -> int:
    return upper_dim(layout) + 4 * layout.board.num_items


class RL2Net(nn.Module):
    """GRU actor-critic: (features, cell, previous action, signal, first) -> logits, value."""

    def __init__(self, features: int, cells_: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        self.pos = nn.Embedding(cells_, 32)
        self.enc = nn.Sequential(nn.Linear(features + 32 + 5 + 2, hidden), nn.ReLU())
        self.gru = nn.GRUCell(hidden, hidden)
        self.pi = nn.Linear(hidden, 5)
        self.v = nn.Linear(hidden, 1)
        with torch.no_grad():  # start by recalling rarely (e^-2 / 4 of a move's odds)
            self.pi.bias[4] = -2.0

    def forward(
        self,
        x: torch.Tensor,
        pos: torch.Tensor,
        prev_action: torch.Tensor,
        signal: torch.Tensor,
        first: torch.Tensor,
        h: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        keep = (1.0 - first)[:, None]
        a = F.one_hot(prev_action, 5).float() * keep
        z = self.enc(torch.cat([x, self.pos(pos), a, signal[:, None] * keep, first[:, None]], 1))
        h = self.gru(z, h * keep)
        return self.pi(h), self.v(h)[:, 0], h


INPUTS = ("x", "pos", "prev_action", "signal", "first")
ACTOR_STATE = ("h", "prev_action", "prev_inventory", "first")


class RL2Actor:
    """The recurrent agent over a batch of episodes: builds its inputs, carries its memory."""

    def __init__(self, layout: Layout, net: RL2Net, batch: int) -> None:
        self.layout, self.net = layout, net
        self.h = torch.zeros(batch, net.hidden)
        self.prev_action = np.zeros(batch, np.int64)
        self.prev_inventory = np.zeros(batch, np.float64)
        self.first = np.ones(batch, np.float32)

    def reset(self, slots: np.ndarray | slice) -> None:
        """New episodes in ``slots``: memory and previous action cleared."""
        self.h[slots] = 0.0
        self.prev_action[slots] = 0
        self.prev_inventory[slots] = 0.0
        self.first[slots] = 1.0

    def inputs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        inventory = obs["inventory"][:, 0]
        signal = (inventory - self.prev_inventory) / max(float(self.layout.goal_score), 1.0)
        return {
            "x": step_features(self.layout, obs),
            "pos": cells(obs["position"], self.layout.board.cols),
            "prev_action": self.prev_action.copy(),
            "signal": (signal * (1.0 - self.first)).astype(np.float32),
            "first": self.first.copy(),
        }

    def forward(self, inp: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits, value) for the batch; advances the memory."""
        with torch.no_grad():
            logits, value, self.h = self.net(*(torch.from_numpy(inp[k]) for k in INPUTS), self.h)
        return logits, value

    def advance(self, actions: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        """Remember the action taken on ``obs``."""
        self.prev_action = np.asarray(actions, np.int64).copy()
        self.prev_inventory = obs["inventory"][:, 0].astype(np.float64)
        self.first = np.zeros_like(self.first)

    def greedy(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        logits, _ = self.forward(self.inputs(obs))
        actions = logits.argmax(1).numpy()
        self.advance(actions, obs)
        return actions


class RL2Policy:
    """The trained RL² agent as a submission: greedy actions, memory across the episode."""

    privileged = False

    def __init__(self, layout: Layout, net: RL2Net, name: str = "rl2") -> None:
        self.actor, self.name = RL2Actor(layout, net, 1), name

    def reset(self, observation: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        self.actor.reset(slice(None))

    def act(self, observation: dict[str, np.ndarray]) -> int:
        return int(self.actor.greedy({k: np.asarray(v)[None] for k, v in observation.items()})[0])

    # The batched protocol: one forward pass a step for every map of a lockstep run.

    def reset_batch(self, observations: dict[str, np.ndarray], info: Any = None) -> None:
        self.actor = RL2Actor(self.actor.layout, self.actor.net, len(observations["position"]))

    def act_batch(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        return self.actor.greedy(observations)


class RL2Trainer(Run):
    """PPO over ``envs`` maps at once; ``run()`` trains (resuming if ``cfg.resume``)."""

    def __init__(self, cfg: RL2Config, progress: bool = True) -> None:
        self.cfg = cfg.validate()
        self.layout = load_layout(cfg.layout)
        self.progress = progress
        self.folder = cfg.folder
        torch.set_num_threads(1)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.Generator(np.random.PCG64([cfg.seed, 0x2112]))
        self.net = RL2Net(feature_dim(self.layout), self.layout.board.num_cells, cfg.hidden)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.total = cfg.bc_steps + cfg.iterations
        self.title = f"RL² on {self.layout.key}, seed {cfg.seed}"
        self.start_run()
        b = cfg.envs
        self.state: State = init_state(self.layout, training_maps(self.layout, self.rng, b))
        self.actor = RL2Actor(self.layout, self.net, b)
        self.finished = self.succeeded = 0  # training episodes since the last evaluation
        self.validation = Validation(self.layout, cfg.eval_maps)

    def _collect(self) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        cfg, state, actor = self.cfg, self.state, self.actor
        t_, b = cfg.rollout, cfg.envs
        buf: dict[str, list[Any]] = {}
        h0 = actor.h.clone()
        for _ in range(t_):
            obs = observe(state)
            inp = actor.inputs(obs)
            logits, value = actor.forward(inp)
            probs = torch.softmax(logits, 1).numpy().astype(np.float64)
            u = self.rng.random(b)[:, None]
            action = np.minimum((np.cumsum(probs, 1) < u).sum(1), 4)
            logp = torch.log_softmax(logits, 1)[torch.arange(b), torch.from_numpy(action)]
            actor.advance(action, obs)
            out = step(state, action)
            done = out["terminated"] | out["truncated"]
            row = inp | {
                "action": action,
                "logp": logp.numpy(),
                "value": value.numpy(),
                "reward": (out["reward"] * cfg.reward_scale).astype(np.float32),
                "done": done.astype(np.float32),
            }
            for k, v in row.items():
                buf.setdefault(k, []).append(v)
            ended = np.flatnonzero(done)
            self.finished += len(ended)
            self.succeeded += int(out["terminated"].sum())
            if len(ended):
                reset_slots(state, ended, training_maps(self.layout, self.rng, len(ended)))
                actor.reset(ended)
        h_save = actor.h.clone()
        _, last_value = actor.forward(actor.inputs(observe(state)))
        actor.h = h_save  # the bootstrap look-ahead must not advance the memory
        data = {k: torch.from_numpy(np.stack(v)) for k, v in buf.items()}  # (T, B, ...)
        # GAE over the rollout; an episode's end cuts the bootstrap.
        adv = torch.zeros(t_, b)
        gae = torch.zeros(b)
        nxt = last_value
        for t in range(t_ - 1, -1, -1):
            nonterm = 1.0 - data["done"][t]
            delta = data["reward"][t] + cfg.gamma * nxt * nonterm - data["value"][t]
            gae = delta + cfg.gamma * cfg.lam * nonterm * gae
            adv[t] = gae
            nxt = data["value"][t]
        data["adv"] = adv
        data["ret"] = adv + data["value"]
        return data, h0

    def _load_expert(self) -> None:
        """The greedy expert's episodes as padded (T, E) sequences of the actor's inputs."""
        from baselines.transitions import load_expert

        cfg = self.cfg
        ds = load_expert(self.layout, "greedy", cfg.dataset_episodes, self.progress)
        cols = ds.step_arrays()
        rows = int(np.searchsorted(cols["episode_id"], cfg.dataset_episodes))
        obs = {k: v[:rows] for k, v in cols["observation"].items()}
        ep = cols["episode_id"][:rows]
        first = np.ones(rows, bool)
        first[1:] = ep[1:] != ep[:-1]
        prev = np.roll(np.arange(rows), 1)
        inventory = obs["inventory"][:, 0]
        goal = max(float(self.layout.goal_score), 1.0)
        flat = {
            "x": step_features(self.layout, obs),
            "pos": cells(obs["position"], self.layout.board.cols),
            "prev_action": np.where(first, 0, cols["action"][:rows][prev]).astype(np.int64),
            "signal": np.where(first, 0.0, (inventory - inventory[prev]) / goal).astype(np.float32),
            "first": first.astype(np.float32),
            "action": cols["action"][:rows].astype(np.int64),
        }
        # Discounted, scaled returns-to-go: the value head's warm-start target.
        reward = cols["reward"][:rows] * cfg.reward_scale
        ret = np.zeros(rows, np.float32)
        acc = 0.0
        for t in range(rows - 1, -1, -1):
            last = t == rows - 1 or first[t + 1]
            acc = reward[t] + (0.0 if last else cfg.gamma * acc)
            ret[t] = acc
        flat["ret"] = ret
        starts = np.flatnonzero(first)
        lengths = np.diff(np.append(starts, rows))
        width = int(lengths.max())
        index = starts[:, None] + np.minimum(np.arange(width)[None, :], lengths[:, None] - 1)
        self.bc = {k: torch.from_numpy(v[index.T]) for k, v in flat.items()}  # (T, E, ...)
        self.bc["valid"] = torch.from_numpy(np.arange(width)[:, None] < lengths[None, :])

    def _bc_step(self) -> float:
        e = self.bc["valid"].shape[1]
        idx = torch.from_numpy(self.rng.choice(e, size=min(self.cfg.bc_episodes, e), replace=False))
        h = torch.zeros(len(idx), self.cfg.hidden)
        valid = self.bc["valid"][:, idx]
        steps = int(valid.any(1).sum())
        ce, vl = [], []
        for t in range(steps):
            logits, value, h = self.net(*(self.bc[k][t, idx] for k in INPUTS), h)
            m = valid[t].float()
            ce.append(F.cross_entropy(logits, self.bc["action"][t, idx], reduction="none") * m)
            vl.append(((value - self.bc["ret"][t, idx]) ** 2) * m)
        n = valid.float().sum()
        loss = torch.stack(ce).sum() / n + self.cfg.value * torch.stack(vl).sum() / n
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.net.parameters(), 0.5)
        self.opt.step()
        return float(loss.detach())

    def _update(self, data: dict[str, torch.Tensor], h0: torch.Tensor) -> float:
        cfg = self.cfg
        b = cfg.envs
        per = b // cfg.minibatches
        losses = []
        for _ in range(cfg.epochs):
            order = torch.from_numpy(self.rng.permutation(b))
            for m in range(cfg.minibatches):
                idx = order[m * per : (m + 1) * per]
                h = h0[idx]
                logps, values, ents = [], [], []
                for t in range(cfg.rollout):
                    logits, value, h = self.net(
                        data["x"][t, idx],
                        data["pos"][t, idx],
                        data["prev_action"][t, idx],
                        data["signal"][t, idx],
                        data["first"][t, idx],
                        h,
                    )
                    logp_all = torch.log_softmax(logits, 1)
                    logps.append(logp_all.gather(1, data["action"][t, idx][:, None])[:, 0])
                    ents.append(-(logp_all.exp() * logp_all).sum(1))
                    values.append(value)
                logp, value, ent = torch.stack(logps), torch.stack(values), torch.stack(ents)
                adv = data["adv"][:, idx]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                ratio = (logp - data["logp"][:, idx]).exp()
                pg = -torch.min(ratio * adv, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv).mean()
                vloss = F.mse_loss(value, data["ret"][:, idx])
                loss = pg + cfg.value * vloss - cfg.entropy * ent.mean()
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.net.parameters(), 0.5)
                self.opt.step()
                losses.append(float(loss.detach()))
        return float(np.mean(losses))

    def evaluate(self) -> dict[str, float]:
        actor = RL2Actor(self.layout, self.net, len(self.validation.maps))

        def policy(state: State) -> tuple[np.ndarray, np.ndarray]:
            return actor.greedy(observe(state)), np.full(state.batch_size, -2, np.int64)

        return self.validation.evaluate(policy)

    def prepare(self) -> None:
        if self.cfg.bc_steps and self.t < self.cfg.bc_steps:
            self._load_expert()

    def train_step(self) -> tuple[str, dict[str, float]]:
        if self.t < self.cfg.bc_steps:
            return "bc", {"loss": self._bc_step()}
        data, h0 = self._collect()
        return "online", {"loss": self._update(data, h0)}

    def curve_extra(self) -> dict[str, Any]:
        done, self.finished, self.succeeded = (self.finished, self.succeeded), 0, 0
        return {"train_success": done[1] / done[0] if done[0] else None}

    def training_extra(self) -> dict[str, Any]:
        online = max(self.t - self.cfg.bc_steps, 0)
        return {"env_steps": online * self.cfg.envs * self.cfg.rollout}

    def write_checkpoint(self, training: dict[str, Any]) -> None:
        save_rl2(self.folder, self.cfg, self.net, training)

    def own_state(self) -> dict[str, Any]:
        return {
            "finished": self.finished,
            "succeeded": self.succeeded,
            "net": self.net.state_dict(),
            "opt": self.opt.state_dict(),
            "core": checkpoints.env_state(self.state),
            "actor": {k: getattr(self.actor, k) for k in ACTOR_STATE},
        }

    def load_own_state(self, d: dict[str, Any]) -> None:
        self.finished, self.succeeded = d["finished"], d["succeeded"]
        self.net.load_state_dict(d["net"])
        self.opt.load_state_dict(d["opt"])
        checkpoints.restore_env(self.state, d["core"])
        for k in ACTOR_STATE:
            setattr(self.actor, k, d["actor"][k].clone() if k == "h" else d["actor"][k].copy())


def save_rl2(folder: Path, cfg: RL2Config, net: RL2Net, training: dict[str, Any]) -> None:
    config = {
        "architecture": ARCHITECTURE,
        "method": "rl2",
        "label": "RL²",
        "layout": cfg.layout,
        "train": cfg.to_dict(),
        "training": training,
    }
    checkpoints.write_checkpoint(folder, net.state_dict(), config)


def load_rl2(folder: Path, config: dict[str, Any], layout: Layout) -> RL2Policy:
    """A saved RL² agent as a submission: the ``baselines.rl2`` entry point of
    ``recallgrid.architectures``."""
    torch.set_num_threads(1)
    where = f"{folder / checkpoints.CONFIG}: field 'train'"
    cfg = RL2Config.from_dict(config["train"], where)
    checkpoints.check_layout(folder, cfg.layout, layout)
    net = RL2Net(feature_dim(layout), layout.board.num_cells, cfg.hidden)
    checkpoints.load_weights(folder / checkpoints.WEIGHTS, {"": net})
    return RL2Policy(layout, net, name=f"RL² seed {cfg.seed}")


@dataclass
class RL2Args(RL2Config):
    """Train the RL² agent (GRU policy, PPO) on one layout with one seed."""

    force: bool = False
    """Overwrite a finished checkpoint in ``out`` (without it, training there is refused)."""


def cli_main(argv: list[str]) -> int:
    import tyro

    from baselines.loop import config_of

    try:
        args = tyro.cli(RL2Args, args=argv, prog="recallgrid train rl2")
        folder = RL2Trainer(config_of(args, RL2Config)).run(force=args.force)
    except ConfigError as e:
        print(f"recallgrid train rl2: {e}", file=sys.stderr)
        return 2
    print(f"checkpoint: {folder}")
    return 0
