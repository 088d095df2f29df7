"""The four value processes of the paper (section 3.1).

Each process turns a level and its parameters into a sequence ``x_0 .. x_H``: the first ``H``
are the visible history (oldest first) and ``x_H`` is the hidden current value.

- ``pure_normal``: every value i.i.d. ``N(level, sigma)``.
- ``progressive_normal``: ``x_k ~ N(x_{k-1}, sigma)`` with ``x_{-1} = level``.
- ``gbm``: geometric Brownian motion, Euler-Maruyama with ``dt = 1``:
  ``x_k = x_{k-1} * exp(mu - sigma^2 / 2 + sigma * eps)``, ``eps ~ N(0, 1)``, ``x_{-1} = level``.
- ``merton``: Merton jump diffusion, ``log(x_k / x_{k-1}) = mu - sigma^2 / 2 + sigma * eps +
  sum_{i=1..N} Y_i`` with ``N ~ Poisson(lambda)`` and ``Y_i ~ N(jump_mu, jump_sigma)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from benchmark.constants import VALUE_LIMIT, VALUE_QUANTUM

PROCESSES = ("pure_normal", "progressive_normal", "gbm", "merton")
PROCESS_PARAMS: dict[str, tuple[str, ...]] = {
    "pure_normal": ("sigma",),
    "progressive_normal": ("sigma",),
    "gbm": ("mu", "sigma"),
    "merton": ("mu", "sigma", "lambda", "jump_mu", "jump_sigma"),
}


@dataclass(frozen=True, eq=False)
class ProcessSet:
    """Some of the four processes with their parameters, as per-process coefficients, so that
    :func:`process_values` computes rows of different processes in one pass."""

    names: tuple[str, ...]
    ids: np.ndarray  # (P,) int64: each process's index in PROCESSES
    sigma: np.ndarray  # (P,)
    drift: np.ndarray  # (P,) mu - sigma^2 / 2 of the log-increment; 0 for the normal processes
    cumulative: np.ndarray  # (P,) bool: increments add up (all but pure_normal)
    multiplicative: np.ndarray  # (P,) bool: gbm and merton
    merton: int  # index of merton in names, -1 if absent
    jump_mu: float
    jump_sigma: float
    jump_rate: float  # lambda

    @classmethod
    def of(cls, params: Mapping[str, Mapping[str, float]]) -> ProcessSet:
        """From ``{process name: {parameter: value}}``, in that order."""
        names = tuple(params)
        for name in names:
            if name not in PROCESSES:
                raise ValueError(f"unknown value process {name!r} (expected one of {PROCESSES})")
        mult = [n in ("gbm", "merton") for n in names]
        # mu - sigma^2 / 2 as a Python float: the same double as the formula written out gives.
        drift = [
            p["mu"] - 0.5 * p["sigma"] ** 2 if m else 0.0
            for p, m in zip(params.values(), mult, strict=True)
        ]
        jumps = params.get("merton", {})
        return cls(
            names=names,
            ids=np.array([PROCESSES.index(n) for n in names], np.int64),
            sigma=np.array([p["sigma"] for p in params.values()], np.float64),
            drift=np.array(drift, np.float64),
            cumulative=np.array([n != "pure_normal" for n in names]),
            multiplicative=np.array(mult),
            merton=names.index("merton") if "merton" in names else -1,
            jump_mu=float(jumps.get("jump_mu", 0.0)),
            jump_sigma=float(jumps.get("jump_sigma", 0.0)),
            jump_rate=float(jumps.get("lambda", 0.0)),
        )


def process_values(
    processes: ProcessSet,
    which: np.ndarray,
    level: np.ndarray,
    eps: np.ndarray,
    n_jumps: np.ndarray | None = None,
    z: np.ndarray | None = None,
) -> np.ndarray:
    """(rows, L) sequences, row ``r`` of process ``processes.names[which[r]]`` from level
    ``level[r]`` and its draws: ``eps`` the standard normals, and for merton rows the jump counts
    ``n_jumps`` and the standard normals ``z`` of their sizes. Clipped to ``VALUE_LIMIT`` and
    quantised. The only place the formulas are written: the map generator and
    :func:`sample_sequence` call it, and a row is the same to the bit whatever rows share its
    call. The arithmetic is compiled (:mod:`.value_kernels`, loaded on first use, so that
    reading a layout needs no numba), except ``exp``, which stays numpy's, so that every value is
    the one the formulas give in numpy."""
    from benchmark.maps.value_kernels import values_after_exp, values_before_exp

    rows, length = eps.shape
    if n_jumps is None or z is None:
        n_jumps, z = np.zeros((rows, length), np.int64), np.zeros((rows, length))
    x = np.empty((rows, length))
    mult = processes.multiplicative[which]
    logs = np.empty((int(mult.sum()), length))
    p = processes
    values_before_exp(which, level, p.sigma, p.drift, p.cumulative, p.multiplicative,
                      p.jump_mu, p.jump_sigma, eps, n_jumps, z, x, logs)  # fmt: skip
    # The constants go in as arguments: a cached kernel would keep the values of globals.
    values_after_exp(which, level, p.multiplicative, np.exp(logs), VALUE_LIMIT, VALUE_QUANTUM, x)
    return x


def sample_sequence(
    rng: np.random.Generator, process: str, level: float, params: dict[str, float], length: int
) -> np.ndarray:
    """A sequence of ``length`` values from one process, clipped to ``VALUE_LIMIT`` and
    quantised (see ``VALUE_QUANTUM``): ``length`` standard normals, and for merton then
    ``length`` Poisson jump counts and ``length`` standard normals for their sizes."""
    processes = ProcessSet.of({process: params})
    eps = rng.standard_normal((1, length))
    row, lv = np.zeros(1, np.int64), np.array([float(level)])
    if process != "merton":
        return process_values(processes, row, lv, eps)[0]
    n_jumps = rng.poisson(params["lambda"], (1, length))
    return process_values(processes, row, lv, eps, n_jumps, rng.standard_normal((1, length)))[0]


def quantise(x: np.ndarray | float) -> np.ndarray:
    """Round to the nearest multiple of ``1 / VALUE_QUANTUM``."""
    return np.rint(np.asarray(x, dtype=np.float64) * VALUE_QUANTUM) / VALUE_QUANTUM  # half to even
