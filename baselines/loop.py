"""What every training run shares: the step loop with a progress bar, evaluations into the
training curves, checkpoints, the wall-time cap, and resuming a stopped run exactly.

A trainer subclasses :class:`Run` and provides one training step, the evaluation, its own
checkpoint and its own part of the resume state; the bookkeeping lives here once.
"""

from __future__ import annotations

import csv
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from baselines import checkpoints
from baselines.methods import ConfigError

# loss_upper / loss_lower: the two DQNs; loss: a single network's (RL²).
CURVE_FIELDS = ("step", "phase", "loss_upper", "loss_lower", "loss", "eps", "val_success",
                "val_return", "val_speed", "train_success", "elapsed_s")  # fmt: skip


class Run:
    """A training run of ``total`` steps, saved to ``folder``. Subclasses set the attributes in
    ``__init__`` (then call :meth:`start_run`) and implement the methods that raise."""

    cfg: Any  # a config with resume, seed, eval_every, checkpoint_every, time_limit_s, to_dict()
    folder: Path
    total: int
    title: str  # for the progress bar and the curves plot
    rng: np.random.Generator
    progress: bool

    def start_run(self) -> None:
        self.t = 0
        self.elapsed = 0.0
        self.curves: list[dict[str, Any]] = []
        self.losses: dict[str, list[float]] = {}  # since the last evaluation, by curve column

    # ---- what a trainer provides

    def prepare(self) -> None:
        """Called once before the loop (after a resume is loaded)."""

    def train_step(self) -> tuple[str, dict[str, float]]:
        """One step at ``self.t``: its phase name and the losses it measured, by curve column
        (``loss_upper``, ``loss_lower`` or ``loss``)."""
        raise NotImplementedError

    def evaluate(self) -> dict[str, float]:
        raise NotImplementedError

    def curve_extra(self) -> dict[str, Any]:
        """More columns for the curve row of an evaluation."""
        return {}

    def training_extra(self) -> dict[str, Any]:
        """More fields for the checkpoint's ``training`` record."""
        return {}

    def write_checkpoint(self, training: dict[str, Any]) -> None:
        raise NotImplementedError

    def own_state(self) -> dict[str, Any]:
        """The trainer's part of the resume state."""
        raise NotImplementedError

    def load_own_state(self, d: dict[str, Any]) -> None:
        raise NotImplementedError

    # ---- shared

    def run(self, stop_at: int | None = None, force: bool = False) -> Path:
        """Train to the end (or to step ``stop_at``, leaving a resumable run); the folder.

        A folder holding a stopped run needs ``cfg.resume``, and one holding a finished
        checkpoint ``force`` (to overwrite it): neither is ever replaced silently."""
        cfg = self.cfg
        if cfg.resume:
            self.load_state_dict(checkpoints.load_resume(self.folder))
        elif (self.folder / checkpoints.RESUME_JSON).exists():
            raise ConfigError(
                f"{self.folder}: holds a stopped run; pass --resume to continue it, or choose "
                "another --out"
            )
        elif not force and any(
            (self.folder / name).exists() for name in (checkpoints.CONFIG, checkpoints.WEIGHTS)
        ):
            raise ConfigError(
                f"{self.folder}: holds a finished checkpoint; pass --force to overwrite it, or "
                "choose another --out"
            )
        self.prepare()
        t0 = time.perf_counter() - self.elapsed
        end = self.total if stop_at is None else min(stop_at, self.total)
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} {task.fields[info]}"),
            TimeElapsedColumn(),
        )
        with Progress(*columns, disable=not self.progress) as bar:
            task = bar.add_task(self.title, total=self.total, completed=self.t, info="")
            while self.t < end:
                phase, losses = self.train_step()
                for name, value in losses.items():
                    self.losses.setdefault(name, []).append(value)
                self.t += 1
                self.elapsed = time.perf_counter() - t0
                if self.t % cfg.eval_every == 0 or self.t == self.total:
                    row = {"step": self.t, "phase": phase, **self.curve_extra()}
                    for name, values in self.losses.items():
                        row[name] = float(np.mean(values)) if values else None
                        values.clear()
                    row |= {"elapsed_s": round(self.elapsed, 2), **self.evaluate()}
                    self.curves.append(row)
                    bar.update(task, info=f"val success {row['val_success']:.2f}")
                bar.update(task, completed=self.t)
                over_time = self.elapsed > cfg.time_limit_s
                if (self.t % cfg.checkpoint_every == 0 and self.t < self.total) or over_time:
                    self.save(complete=False)
                if over_time and self.t < self.total:
                    print(
                        f"time limit {cfg.time_limit_s:.0f} s reached at step {self.t}/"
                        f"{self.total}: saved; continue with --resume and a larger "
                        "--time-limit-s",
                        file=sys.stderr,
                    )
                    return self.folder
        self.save(complete=self.t >= self.total)
        return self.folder

    def save(self, complete: bool) -> None:
        """The checkpoint and curves; the resume state until the run is complete."""
        last = self.curves[-1] if self.curves else {}
        training = {
            "complete": complete,
            "steps_done": self.t,
            "steps_total": self.total,
            "seconds": round(self.elapsed, 2),
            "torch": torch.__version__,
            "validation": {k: last.get(k) for k in ("val_success", "val_return", "val_speed")},
            **self.training_extra(),
        }
        self.write_checkpoint(training)
        write_curves(self.folder, self.curves, self.title)
        if complete:
            checkpoints.remove_resume(self.folder)
        else:
            checkpoints.save_resume(self.folder, self.state_dict())

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": self.cfg.to_dict(),
            "t": self.t,
            "elapsed": self.elapsed,
            "curves": self.curves,
            "losses": self.losses,
            "own": self.own_state(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        where = self.folder / checkpoints.RESUME_JSON
        saved = type(self.cfg).from_dict(d["config"], str(where)).to_dict()
        now = self.cfg.to_dict()
        diff = [k for k, v in saved.items() if now[k] != v and k != "resume"]
        if diff:
            raise ConfigError(
                f"{where}: the stopped run had a different config (field(s) {', '.join(diff)}); "
                "resume with the same flags"
            )
        self.t, self.elapsed = d["t"], d["elapsed"]
        self.curves, self.losses = d["curves"], d["losses"]
        self.load_own_state(d["own"])
        # Last: loading the trainer's state may draw training maps from the generator.
        self.rng.bit_generator.state = d["rng"]
        torch.set_rng_state(d["torch_rng"])


def write_curves(folder: Path, rows: list[dict[str, Any]], title: str) -> None:
    """``curves.csv`` and ``curves.png`` (validation success and speed, losses) of a run."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "curves.csv", "w", newline="") as f:
        w = csv.DictWriter(f, CURVE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in CURVE_FIELDS})
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax1.plot(steps, [r["val_success"] for r in rows], label="success")
    ax1.plot(steps, [r["val_speed"] for r in rows], label="speed wrt optimal")
    ax1.set_ylim(-0.02, 1.02)
    ax1.set_xlabel("step")
    ax1.legend()
    ax1.set_title("validation maps")
    for name in ("loss_upper", "loss_lower", "loss"):
        pts = [(r["step"], r[name]) for r in rows if r.get(name) is not None]
        if pts:
            ax2.plot(*zip(*pts, strict=True), label=name.removeprefix("loss_"))
    ax2.set_yscale("log")
    ax2.set_xlabel("step")
    ax2.set_title("loss")
    ax2.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(folder / "curves.png", dpi=80)
    plt.close(fig)


def config_of(args: Any, cls: type) -> Any:
    """The ``cls`` config of parsed command-line ``args`` (a subclass adding CLI-only flags)."""
    return cls(**{f.name: getattr(args, f.name) for f in fields(cls)})
