"""The paper's methods (Tables 1-4) as named configs, and the training config of one run.

A :class:`Method` fixes what the paper varies between its rows: whether behavioural cloning and
conservative Q-learning are used, which expert the demonstrations come from, whether the lower
policy may recall, what extra subgoal the upper policy has, and the upper policy's reward.
:class:`TrainConfig` holds everything else about a run; ``recallgrid train`` fills it from the
command line (one flag per field, documented by the field's docstring).
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path
from typing import Annotated, Any

from benchmark.maps.layouts import BUILTIN_LAYOUTS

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


class ConfigIO:
    """JSON round trip and range checks shared by the training configs (dataclasses with
    ``layout``, ``out`` and ``resume`` fields)."""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)  # type: ignore[call-overload]
        return d | {"out": None if d["out"] is None else str(d["out"]), "resume": False}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> Any:
        """The config of a checkpoint's or resume state's JSON; ``ConfigError`` names the field."""
        fs = fields(cls)  # type: ignore[arg-type]
        unknown = sorted(set(d) - {f.name for f in fs})
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)}")
        for f in fs:
            required = f.default is MISSING and f.default_factory is MISSING
            if required and f.name not in d:
                raise ConfigError(f"{where}: missing field {f.name!r}")
            want = _JSON_TYPES.get(str(f.type))
            v = d.get(f.name)
            bad = want is not None and (
                not isinstance(v, want) or (f.type != "bool" and isinstance(v, bool))
            )
            if f.name in d and bad:
                raise ConfigError(f"{where}: field {f.name!r} must be {f.type}, got {v!r}")
        kw = dict(d)
        if kw.get("out") is not None:
            kw["out"] = Path(kw["out"])
        try:
            return cls(**kw).validate()  # type: ignore[attr-defined]
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None

    def check(
        self,
        at_least_1: tuple[str, ...] = (),
        non_negative: tuple[str, ...] = (),
        positive: tuple[str, ...] = (),
        unit: tuple[str, ...] = (),
        unit_open: tuple[str, ...] = (),
    ) -> None:
        """The layout, then each named field in its range (``unit``: [0, 1]; ``unit_open``:
        [0, 1)); raises ``ConfigError`` naming the first that is out."""
        layout = getattr(self, "layout")  # noqa: B009
        if layout not in BUILTIN_LAYOUTS:
            raise ConfigError(
                f"layout: unknown {layout!r}; expected one of {', '.join(BUILTIN_LAYOUTS)}"
            )
        rules = (
            (at_least_1, lambda v: v >= 1, "must be at least 1"),
            (non_negative, lambda v: v >= 0, "must be non-negative"),
            (positive, lambda v: v > 0, "must be positive"),
            (unit, lambda v: 0.0 <= v <= 1.0, "must be in [0, 1]"),
            (unit_open, lambda v: 0.0 <= v < 1.0, "must be in [0, 1)"),
        )
        for names, ok, what in rules:
            for name in names:
                if not ok(getattr(self, name)):
                    raise ConfigError(f"{name}: {what}, got {getattr(self, name)}")


_JSON_TYPES: dict[str, type | tuple[type, ...]] = {
    "int": int,
    "float": (int, float),
    "bool": bool,
    "str": str,
    "MethodArg": str,
}


try:  # tyro reads the docstrings below as help; without it the markers are inert
    import tyro

    MethodArg = Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="METHOD")]
except ImportError:  # pragma: no cover
    MethodArg = str  # type: ignore[misc]


@dataclass
class TrainConfig(ConfigIO):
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
        self.check(
            at_least_1=("envs", "batch_size", "hidden", "target_every", "upper_period", "replay",
                        "eval_every", "eval_maps", "checkpoint_every", "dataset_episodes"),
            non_negative=("bc_steps", "offline_steps", "online_steps", "seed", "cql_alpha",
                          "rnd_weight"),
            positive=("lr", "time_limit_s"),
            unit_open=("gamma_upper", "gamma_lower"),
            unit=("eps_end",),
        )  # fmt: skip
        if not (self.eps_start == -1.0 or 0.0 <= self.eps_start <= 1.0):
            raise ConfigError(f"eps_start: must be in [0, 1] or -1, got {self.eps_start}")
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
