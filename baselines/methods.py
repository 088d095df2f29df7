"""The paper's methods (Tables 1-4) as named configs, and the training config of one run.

A :class:`Method` fixes what the paper varies between its rows: whether behavioural cloning and
conservative Q-learning are used, which expert the demonstrations come from, whether the lower
policy may recall, what extra subgoal the upper policy has, and the upper policy's reward.
:class:`TrainConfig` holds everything else about a run; ``recallgrid train`` fills it from the
command line (one flag per field, documented by the field's docstring).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Annotated, Any

from benchmark.layouts import LAYOUT_NAMES

EXPERTS = ("greedy", "optimal")
UPPER_EXTRAS = ("none", "initial_position", "recall")
UPPER_REWARDS = ("env_progress", "progress")


class ConfigError(ValueError):
    """A training config or checkpoint config that cannot be used; names the field."""


@dataclass(frozen=True)
class Method:
    """One row of the paper's tables."""

    name: str  # command-line name
    label: str  # the paper's row label
    bc: bool  # behavioural cloning from the expert dataset before reinforcement learning
    cql: bool  # conservative Q-learning on top of the TD loss
    expert: str  # whose demonstrations: "greedy" or "optimal"
    lower_recall: bool  # the lower policy's actions include recall
    upper_extra: str  # extra upper choice: "none", "initial_position" (a subgoal) or "recall"
    upper_reward: str  # "env_progress": R_u = sum r + 0.1 gs (eq. 1); "progress": R_u = gs
    doc: str


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("base", "Base", False, False, "greedy", True, "none", "env_progress",
               "no BC, no CQL: both DQNs learn online from scratch"),
        Method("cql", "CQL", True, True, "greedy", True, "none", "env_progress",
               "BC from the greedy expert, then CQL"),
        Method("cql-star", "CQL*", True, True, "optimal", True, "none", "env_progress",
               "BC from the optimal expert, then CQL"),
        Method("cql-r", "CQL-R", True, True, "greedy", False, "none", "env_progress",
               "CQL with recall removed from the lower policy"),
        Method("cql-star-r", "CQL*-R", True, True, "optimal", False, "none", "env_progress",
               "CQL* with recall removed from the lower policy"),
        Method("ip", "IP", True, True, "greedy", True, "initial_position", "env_progress",
               "CQL, and the upper policy may pick the initial position as a subgoal"),
        Method("ip-mr", "IP + MR", True, True, "greedy", True, "initial_position", "progress",
               "IP with the upper reward reduced to progress, R_u = gs"),
        Method("rh-mr", "RH + MR", True, True, "greedy", False, "recall", "progress",
               "the upper policy alone decides recall (the lower only moves); R_u = gs"),
    )
}  # fmt: skip


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ConfigError(f"method: unknown {name!r}; expected one of {', '.join(METHODS)}")
    return METHODS[name]


try:  # tyro reads the docstrings below as help; without it the markers are inert
    import tyro

    MethodArg = Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="METHOD")]
except ImportError:  # pragma: no cover
    MethodArg = str  # type: ignore[misc]


@dataclass
class TrainConfig:
    """Train one of the paper's hierarchical DQN methods on one layout with one seed."""

    method: MethodArg
    """One of base, cql, cql-star, cql-r, cql-star-r, ip, ip-mr, rh-mr (RL²: train rl2 --help)."""
    layout: str = "maze"
    """maze, no_walls, cross or unbalanced_cross."""
    seed: int = 0
    """Seeds torch, exploration and the training maps; the same seed gives the same weights."""
    out: Path | None = None
    """Checkpoint folder (default: checkpoints/<layout>/<method>/seed<S>)."""
    bc_steps: int = 1000
    """Behavioural-cloning gradient steps on the expert dataset (methods with BC)."""
    offline_steps: int = 1000
    """Offline CQL gradient steps on the expert dataset after BC (methods with CQL)."""
    online_steps: int = 1500
    """Online steps: each steps every training map once and makes one update per level."""
    envs: int = 32
    """Training maps stepped at once through the batched core."""
    dataset_episodes: int = 1000
    """Episodes of the expert dataset used (built into the cache if it is missing)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    lr: float = 5e-4
    """Adam learning rate of both policies."""
    hidden: int = 128
    """Width of the two hidden layers of each Q-network."""
    gamma_upper: float = 0.9
    """Discount per upper decision (one subgoal)."""
    gamma_lower: float = 0.9
    """Discount per primitive step of the lower policy."""
    cql_alpha: float = 1.0
    """Weight of the conservative term logsumexp Q(s, .) - Q(s, a_data)."""
    target_every: int = 250
    """Gradient steps between target-network copies."""
    eps_start: float = -1.0
    """Initial exploration rate of the online phase (-1: 1.0 without BC, 0.1 with BC)."""
    eps_end: float = 0.02
    """Exploration rate at the end of the online phase (linear decay)."""
    upper_period: int = 30
    """n: the upper policy is called again after this many steps without reaching its subgoal."""
    replay: int = 200_000
    """Capacity of each online replay buffer."""
    her: bool = False
    """Hindsight relabelling of the lower policy's goals with items reached on the way."""
    rnd: bool = False
    """Random network distillation bonus on the lower policy's reward."""
    rnd_weight: float = 0.1
    """Scale of the RND bonus."""
    eval_every: int = 500
    """Steps between evaluations on the validation maps (training seeds, never evaluation)."""
    eval_maps: int = 64
    """Validation maps per evaluation."""
    checkpoint_every: int = 1000
    """Steps between checkpoints (weights and the full resume state)."""
    resume: bool = False
    """Continue a stopped run from the resume state in ``out``."""
    time_limit_s: float = 300.0
    """Hard cap on wall time (the 5-minute budget): past it the run saves and stops."""

    def validate(self) -> TrainConfig:
        """Raise :class:`ConfigError` naming the first bad field; returns self."""
        get_method(self.method)
        if self.layout not in LAYOUT_NAMES:
            raise ConfigError(
                f"layout: unknown {self.layout!r}; expected one of {', '.join(LAYOUT_NAMES)}"
            )
        positive = (
            "envs",
            "batch_size",
            "hidden",
            "target_every",
            "upper_period",
            "replay",
            "eval_every",
            "eval_maps",
            "checkpoint_every",
            "dataset_episodes",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be at least 1, got {getattr(self, name)}")
        for name in ("bc_steps", "offline_steps", "online_steps", "seed"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: must be non-negative, got {getattr(self, name)}")
        for name in ("gamma_upper", "gamma_lower"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ConfigError(f"{name}: must be in [0, 1), got {getattr(self, name)}")
        for name in ("lr", "time_limit_s"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name}: must be positive, got {getattr(self, name)}")
        for name in ("cql_alpha", "rnd_weight"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: must be non-negative, got {getattr(self, name)}")
        if not (self.eps_start == -1.0 or 0.0 <= self.eps_start <= 1.0):
            raise ConfigError(f"eps_start: must be in [0, 1] or -1, got {self.eps_start}")
        if not 0.0 <= self.eps_end <= 1.0:
            raise ConfigError(f"eps_end: must be in [0, 1], got {self.eps_end}")
        return self

    @property
    def spec(self) -> Method:
        return get_method(self.method)

    @property
    def folder(self) -> Path:
        return self.out or Path("checkpoints") / self.layout / self.method / f"seed{self.seed}"

    @property
    def initial_eps(self) -> float:
        if self.eps_start >= 0:
            return self.eps_start
        return 0.1 if self.spec.bc else 1.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["out"] = None if self.out is None else str(self.out)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}")
        if "method" not in d:
            raise ConfigError(f"{where}: missing field 'method'")
        kw = dict(d)
        if kw.get("out") is not None:
            kw["out"] = Path(kw["out"])
        checks: dict[str, type | tuple[type, ...]] = {
            "int": int,
            "float": (int, float),
            "bool": bool,
            "str": str,
        }
        for f in fields(cls):
            want = checks.get("str" if f.name == "method" else str(f.type))
            v = kw.get(f.name)
            bad = want is not None and (
                not isinstance(v, want) or (f.type != "bool" and isinstance(v, bool))
            )
            if f.name in kw and bad:
                raise ConfigError(f"{where}: field {f.name!r} must be {f.type}, got {v!r}")
        try:
            return cls(**kw).validate()
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
