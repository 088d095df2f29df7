"""Training one method on one layout with one seed: ``recallgrid train METHOD --layout L --seed S``.

Three phases, counted on one step counter:

1. behavioural cloning (``bc_steps``): cross-entropy of each Q-network's choices against the
   expert's, on the expert dataset cut into subgoal segments (methods with BC);
2. offline CQL (``offline_steps``): double-DQN TD loss plus the conservative term on the expert
   data (methods with CQL);
3. online (``online_steps``): the agent plays ``envs`` training maps at once through the batched
   core with decaying epsilon-greedy exploration; every step adds its transitions to the replay
   buffers and makes one update of each policy (half expert, half online data where there is
   expert data; the conservative term stays on for CQL methods).

Every ``eval_every`` steps the greedy agent plays validation maps (training seeds; never the
evaluation sets) and the figures go to ``curves.csv`` and ``curves.png``. Every
``checkpoint_every`` steps, and at the end, the weights and config are saved and, until the run
completes, the full resume state: a stopped run resumes (``--resume``) to the same weights as an
uninterrupted one.
"""

from __future__ import annotations

import copy
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from baselines import checkpoints
from baselines.agent import Controller
from baselines.features import upper_dim
from baselines.loop import Run, config_of
from baselines.maps import Validation, training_maps
from baselines.methods import ConfigError, TrainConfig
from baselines.networks import RND, masked
from baselines.replay import Replay
from baselines.transitions import (
    expert_transitions,
    load_expert,
    lower_reward,
    upper_reward,
)
from benchmark.core.observation import observe
from benchmark.core.rules import State, init_state, reset_slots, step
from benchmark.maps.layouts import load_layout


@dataclass
class Level:
    """One policy level: its network, target network, optimiser and replay buffers."""

    net: torch.nn.Module
    target: torch.nn.Module
    opt: torch.optim.Optimizer
    online: Replay
    expert: Replay | None


class Trainer(Run):
    """One training run; ``run()`` does it, resuming from ``cfg.folder`` if ``cfg.resume``."""

    def __init__(self, cfg: TrainConfig, progress: bool = True) -> None:
        self.cfg = cfg.validate()
        self.method = cfg.spec
        self.layout = load_layout(cfg.layout)
        self.progress = progress
        self.folder = cfg.folder
        torch.set_num_threads(1)  # bit-reproducible, and sweeps run one run per core
        torch.manual_seed(cfg.seed)
        self.rng = np.random.Generator(np.random.PCG64([cfg.seed, 0x5EED]))
        upper, lower = checkpoints.build_networks(self.layout, cfg.hidden)
        self.upper = self._level(upper, cfg)
        self.lower = self._level(lower, cfg)
        self.rnd = RND(self.layout.board.num_cells) if cfg.rnd else None
        self.rnd_opt = torch.optim.Adam(self.rnd.parameters(), lr=cfg.lr) if self.rnd else None
        self.controller = Controller(self.layout, self.method, upper, lower, cfg.upper_period)
        self.uses_expert = self.method.bc or self.method.cql
        self.phases = [
            ("bc", cfg.bc_steps if self.method.bc else 0),
            ("offline", cfg.offline_steps if self.method.cql else 0),
            ("online", cfg.online_steps),
        ]
        self.total = sum(n for _, n in self.phases)
        self.title = f"{self.method.label} on {self.layout.key}, seed {cfg.seed}"
        self.start_run()
        self.state: State | None = None
        self.validation = Validation(self.layout, cfg.eval_maps)

    @staticmethod
    def _level(net: torch.nn.Module, cfg: TrainConfig) -> Level:
        target = copy.deepcopy(net)
        for p in target.parameters():
            p.requires_grad_(False)
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        return Level(net, target, opt, Replay(cfg.replay), None)

    # ----------------------------------------------------------------------------------------
    # Phases and losses

    def phase(self, t: int) -> str:
        for name, n in self.phases:
            if t < n:
                return name
            t -= n
        return "done"

    def eps(self) -> float:
        n = self.cfg.online_steps
        k = self.t - (self.total - n)
        frac = min(max(k / max(n - 1, 1), 0.0), 1.0)
        return self.cfg.initial_eps + frac * (self.cfg.eps_end - self.cfg.initial_eps)

    def _load_expert(self) -> None:
        ds = load_expert(self.layout, self.method.expert, self.cfg.dataset_episodes, self.progress)
        upper, lower = expert_transitions(
            self.layout, self.method, ds, self.cfg.dataset_episodes, self.cfg.upper_period
        )
        self.upper.expert = Replay.of(upper)
        self.lower.expert = Replay.of(lower)

    def _sample(self, level: Level, online: bool) -> dict[str, torch.Tensor] | None:
        n = self.cfg.batch_size
        if not online:
            return level.expert.sample(n, self.rng) if level.expert else None
        if len(level.online) < n // 4:
            return None
        if level.expert is None:
            return level.online.sample(n, self.rng)
        a, b = level.expert.sample(n // 2, self.rng), level.online.sample(n - n // 2, self.rng)
        return {k: torch.cat([a[k], b[k]]) for k in a}

    def _loss(self, level: Level, batch: dict[str, torch.Tensor], phase: str) -> torch.Tensor:
        upper = level is self.upper
        gamma = self.cfg.gamma_upper if upper else self.cfg.gamma_lower
        if upper:
            q = level.net(batch["x"])
            mask = batch["mask"]
        else:
            q = level.net(batch["pos"], batch["goal"])
            mask = self.controller.lower_mask.expand_as(q)
        qm = masked(q, mask)
        a = batch["action"]
        if phase == "bc":
            return F.cross_entropy(qm, a)
        qa = q.gather(1, a[:, None])[:, 0]
        with torch.no_grad():
            if upper:
                nmask = batch["next_mask"]
                nxt = level.net(batch["next_x"])
                tq = level.target(batch["next_x"])
            else:
                nxt = level.net(batch["next_pos"], batch["goal"])
                nmask = mask
                tq = level.target(batch["next_pos"], batch["goal"])
            best = masked(nxt, nmask).argmax(1)
            y = (
                batch["reward"].float()
                + gamma * (~batch["done"]).float() * tq.gather(1, best[:, None])[:, 0]
            )
        loss = F.smooth_l1_loss(qa, y)
        if self.method.cql:
            loss = loss + self.cfg.cql_alpha * (torch.logsumexp(qm, 1) - qa).mean()
        return loss

    def _update(self, level: Level, phase: str) -> float | None:
        batch = self._sample(level, online=phase == "online")
        if batch is None:
            return None
        loss = self._loss(level, batch, phase)
        level.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(level.net.parameters(), 10.0)
        level.opt.step()
        return float(loss.detach())

    # ----------------------------------------------------------------------------------------
    # Online play

    def _start_online(self) -> None:
        b, f = self.cfg.envs, upper_dim(self.layout)
        self.state = init_state(self.layout, training_maps(self.layout, self.rng, b))
        self.controller.begin(b)
        n1 = self.layout.board.num_items + 1
        p = self.cfg.upper_period
        self.seg = {
            "open": np.zeros(b, bool),
            "x": np.zeros((b, f), np.float32),
            "mask": np.zeros((b, n1), bool),
            "choice": np.zeros(b, np.int64),
            "rsum": np.zeros(b, np.float64),
            "inv0": np.zeros(b, np.float64),
            # the lower steps of the open segment, for hindsight relabelling
            "n": np.zeros(b, np.int64),
            "pos": np.zeros((b, p), np.int64),
            "action": np.zeros((b, p), np.int64),
            "reward": np.zeros((b, p), np.float32),
            "next_pos": np.zeros((b, p), np.int64),
        }

    def _close_segments(
        self, slots: np.ndarray, next_x: np.ndarray, next_mask: np.ndarray, done: bool
    ) -> None:
        seg, state = self.seg, self.state
        assert state is not None
        slots = slots[seg["open"][slots]]
        if len(slots) == 0:
            return
        goal = max(float(self.layout.goal_score), 1.0)
        progress = (state.inventory[slots] - seg["inv0"][slots]) / goal
        self.upper.online.add(
            {
                "x": seg["x"][slots],
                "mask": seg["mask"][slots],
                "action": seg["choice"][slots],
                "reward": upper_reward(self.method, seg["rsum"][slots], progress).astype(
                    np.float32
                ),
                "next_x": next_x,
                "next_mask": next_mask,
                "done": np.full(len(slots), done),
            }
        )
        seg["open"][slots] = False

    def _online_step(self) -> None:
        state, seg, cfg = self.state, self.seg, self.cfg
        assert state is not None
        n = self.layout.board.num_items
        obs = observe(state)
        actions, _, dec = self.controller.act(obs, self.eps(), self.rng)
        new = np.flatnonzero(dec.need)
        # A new decision ends the slot's open segment and opens the next.
        still = new[seg["open"][new]]
        self._close_segments(still, dec.features[still], dec.mask[still], done=False)
        seg["open"][new] = True
        seg["x"][new], seg["mask"][new] = dec.features[new], dec.mask[new]
        seg["choice"][new] = dec.choice[new]
        seg["rsum"][new] = 0.0
        seg["inv0"][new] = state.inventory[new]
        seg["n"][new] = 0
        pos = state.pos.copy()
        out = step(state, actions)
        reward = out["reward"]
        seg["rsum"] += reward
        ended = out["terminated"] | out["truncated"]
        choice = dec.choice
        reached = np.where(choice < n, out["picked"] == choice, state.pos == state.start)
        live = np.flatnonzero(dec.lower)
        r_l = lower_reward(reached[live], reward[live].astype(np.float32))
        if self.rnd is not None:
            with torch.no_grad():
                bonus = self.rnd(torch.from_numpy(state.pos[live])).numpy()
            r_l = r_l + cfg.rnd_weight * bonus.astype(np.float32)
        self.lower.online.add(
            {
                "pos": pos[live],
                "goal": dec.goal_cell[live],
                "action": actions[live],
                "reward": r_l.astype(np.float32),
                "next_pos": state.pos[live].copy(),
                "done": reached[live] | ended[live],
            }
        )
        if cfg.her:
            self._hindsight(live, pos, actions, reward, out["picked"], choice, dec.goal_cell)
        # Finished episodes: close their segments, start new maps.
        done_slots = np.flatnonzero(ended)
        if len(done_slots):
            self._close_segments(
                done_slots, seg["x"][done_slots], seg["mask"][done_slots], done=True
            )
            reset_slots(state, done_slots, training_maps(self.layout, self.rng, len(done_slots)))
            self.controller.reset(done_slots)

    def _hindsight(
        self,
        live: np.ndarray,
        pos: np.ndarray,
        actions: np.ndarray,
        reward: np.ndarray,
        picked: np.ndarray,
        choice: np.ndarray,
        goal_cell: np.ndarray,
    ) -> None:
        """Relabel the open segment's lower steps with an item picked on the way (HER)."""
        seg, state = self.seg, self.state
        assert state is not None
        k = np.minimum(seg["n"][live], self.cfg.upper_period - 1)
        seg["pos"][live, k], seg["action"][live, k] = pos[live], actions[live]
        seg["reward"][live, k], seg["next_pos"][live, k] = reward[live], state.pos[live]
        seg["n"][live] = k + 1
        for b in live[(picked[live] >= 0) & (picked[live] != choice[live])]:
            m = int(seg["n"][b])
            hit = np.zeros(m, bool)
            hit[-1] = True
            goal = np.full(m, state.item_cells[b, picked[b]], np.int64)
            self.lower.online.add(
                {
                    "pos": seg["pos"][b, :m].copy(),
                    "goal": goal,
                    "action": seg["action"][b, :m].copy(),
                    "reward": lower_reward(hit, seg["reward"][b, :m]).astype(np.float32),
                    "next_pos": seg["next_pos"][b, :m].copy(),
                    "done": hit,
                }
            )

    # ----------------------------------------------------------------------------------------
    # Evaluation, curves, checkpoints

    def evaluate(self) -> dict[str, float]:
        """The greedy agent on the validation maps: success, mean return, speed wrt optimal."""
        live = self.controller
        ctrl = Controller(self.layout, self.method, live.upper, live.lower, self.cfg.upper_period)
        ctrl.begin(len(self.validation.maps))

        def policy(state: State) -> tuple[np.ndarray, np.ndarray]:
            actions, subgoals, _ = ctrl.act(observe(state))
            return actions, subgoals

        return self.validation.evaluate(policy)

    def write_checkpoint(self, training: dict[str, Any]) -> None:
        live = self.controller
        checkpoints.save_checkpoint(self.folder, self.cfg, live.upper, live.lower, training)

    def curve_extra(self) -> dict[str, Any]:
        return {"eps": round(self.eps(), 4)}

    def prepare(self) -> None:
        if self.uses_expert:
            self._load_expert()

    def train_step(self) -> tuple[str, dict[str, float]]:
        phase = self.phase(self.t)
        if phase == "online":
            if self.state is None:
                self._start_online()
            self._online_step()
        losses = {}
        for name, level in (("upper", self.upper), ("lower", self.lower)):
            loss = self._update(level, phase)
            if loss is not None:
                losses[f"loss_{name}"] = loss
        if self.rnd is not None and phase == "online" and self.rnd_opt is not None:
            b = self.lower.online.sample(self.cfg.batch_size, self.rng)
            rnd_loss = self.rnd(b["next_pos"]).mean()
            self.rnd_opt.zero_grad(set_to_none=True)
            rnd_loss.backward()
            self.rnd_opt.step()
        if (self.t + 1) % self.cfg.target_every == 0:
            for level in (self.upper, self.lower):
                level.target.load_state_dict(level.net.state_dict())
        return phase, losses

    def own_state(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        for name, level in (("upper", self.upper), ("lower", self.lower)):
            d[name] = {
                "net": level.net.state_dict(),
                "target": level.target.state_dict(),
                "opt": level.opt.state_dict(),
                "online": level.online.state_dict(),
            }
        if self.rnd is not None and self.rnd_opt is not None:
            d["rnd"] = {"net": self.rnd.state_dict(), "opt": self.rnd_opt.state_dict()}
        if self.state is not None:
            d["env"] = {
                "core": checkpoints.env_state(self.state),
                "choice": self.controller.choice,
                "age": self.controller.age,
                "seg": self.seg,
            }
        return d

    def load_own_state(self, d: dict[str, Any]) -> None:
        for name, level in (("upper", self.upper), ("lower", self.lower)):
            level.net.load_state_dict(d[name]["net"])
            level.target.load_state_dict(d[name]["target"])
            level.opt.load_state_dict(d[name]["opt"])
            level.online.load_state_dict(d[name]["online"])
        if self.rnd is not None and self.rnd_opt is not None:
            self.rnd.load_state_dict(d["rnd"]["net"])
            self.rnd_opt.load_state_dict(d["rnd"]["opt"])
        if "env" in d:
            env = d["env"]
            self._start_online()
            assert self.state is not None
            checkpoints.restore_env(self.state, env["core"])
            self.controller.choice[...] = env["choice"]
            self.controller.age[...] = env["age"]
            for k, v in env["seg"].items():
                self.seg[k][...] = v


def train(cfg: TrainConfig, progress: bool = True, force: bool = False) -> Path:
    """Run ``cfg`` to the end; returns the checkpoint folder (``force``: overwrite a finished
    checkpoint there)."""
    return Trainer(cfg, progress).run(force=force)


@dataclass
class TrainArgs(TrainConfig):
    """Train one of the paper's hierarchical DQN methods on one layout with one seed."""

    force: bool = False
    """Overwrite a finished checkpoint in ``out`` (without it, training there is refused)."""


def cli_main(argv: list[str]) -> int:
    import tyro

    if argv and argv[0] == "rl2":
        from baselines.rl2 import cli_main as rl2_main

        return rl2_main(argv[1:])

    try:
        args = tyro.cli(TrainArgs, args=argv, prog="recallgrid train")
        folder = train(config_of(args, TrainConfig), force=args.force)
    except ConfigError as e:
        print(f"recallgrid train: {e}", file=sys.stderr)
        return 2
    info = json.loads((folder / checkpoints.CONFIG).read_text())["training"]
    print(f"checkpoint: {folder} ({info['seconds']} s, validation {info['validation']})")
    return 0
