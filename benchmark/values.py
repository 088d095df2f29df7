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

import numpy as np

from benchmark.constants import VALUE_LIMIT, VALUE_QUANTUM

PROCESSES = ("pure_normal", "progressive_normal", "gbm", "merton")
PROCESS_PARAMS: dict[str, tuple[str, ...]] = {
    "pure_normal": ("sigma",),
    "progressive_normal": ("sigma",),
    "gbm": ("mu", "sigma"),
    "merton": ("mu", "sigma", "lambda", "jump_mu", "jump_sigma"),
}


def sample_sequence(
    rng: np.random.Generator, process: str, level: float, params: dict[str, float], length: int
) -> np.ndarray:
    """A sequence of ``length`` values from one process, clipped to ``VALUE_LIMIT`` and
    quantised (see ``VALUE_QUANTUM``)."""
    if process not in PROCESSES:
        raise ValueError(f"unknown value process {process!r} (expected one of {PROCESSES})")
    eps = rng.standard_normal(length)
    if process != "merton":
        return process_values(process, level, params, eps)
    n_jumps = rng.poisson(params["lambda"], length)
    return process_values(process, level, params, eps, n_jumps, rng.standard_normal(length))


def process_values(
    process: str,
    level: float | np.ndarray,
    params: dict[str, float],
    eps: np.ndarray,
    n_jumps: np.ndarray | None = None,
    z: np.ndarray | None = None,
) -> np.ndarray:
    """The values of ``process`` from its draws, along the last axis (any leading axes are
    independent sequences, ``level`` broadcasting against them): ``eps`` the standard normals,
    and for ``merton`` the jump counts and the standard normals of their sizes. Clipped to
    ``VALUE_LIMIT`` and quantised. :func:`sample_sequence` and the batched map generator both
    compute values here, so the formulas exist once."""
    sigma = params["sigma"]
    if process == "pure_normal":
        x = level + sigma * eps
    elif process == "progressive_normal":
        x = level + np.cumsum(sigma * eps, axis=-1)
    elif process == "gbm":
        x = level * np.exp(np.cumsum(params["mu"] - 0.5 * sigma**2 + sigma * eps, axis=-1))
    elif process == "merton":
        assert n_jumps is not None and z is not None
        # The sum of N i.i.d. N(mu_J, sigma_J) jumps is N(N mu_J, sqrt(N) sigma_J).
        jumps = n_jumps * params["jump_mu"] + np.sqrt(n_jumps) * params["jump_sigma"] * z
        x = level * np.exp(np.cumsum(params["mu"] - 0.5 * sigma**2 + sigma * eps + jumps, axis=-1))
    else:
        raise ValueError(f"unknown value process {process!r} (expected one of {PROCESSES})")
    return quantise(np.clip(x, -VALUE_LIMIT, VALUE_LIMIT))


def quantise(x: np.ndarray | float) -> np.ndarray:
    """Round to the nearest multiple of ``1 / VALUE_QUANTUM``."""
    return np.round(np.asarray(x, dtype=np.float64) * VALUE_QUANTUM) / VALUE_QUANTUM
