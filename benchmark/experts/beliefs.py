"""Beliefs over hidden values: each of the four value processes fitted to a visible history by
maximum likelihood, weighted by BIC, their one-step predictions mixed, and value scenarios drawn
from the mixture under what the generator guarantees (for the belief planner)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from benchmark.constants import NUM_TYPES
from benchmark.maps.layouts import Layout
from benchmark.maps.values import quantise

_LOG_2PI = math.log(2 * math.pi)
# Lower bounds on fitted spreads: a 10-value history can make an unbounded MLE degenerate.
_MIN_SIGMA = 0.05  # normal processes, in value units
_MIN_LOG_SIGMA = 0.005  # log-return processes
_MAX_JUMPS = 3  # Merton: the mixture over jump counts is truncated here


@dataclass(frozen=True)
class ProcessFit:
    """One process fitted to one history: its MLE parameters and maximised log-likelihood.

    ``loglik`` is the density of the whole history in value units (log-return models include
    the Jacobian), so fits of different processes compare; ``n_params`` counts the level too.
    """

    process: str
    params: dict[str, float]
    loglik: float
    n_params: int
    last: float  # the newest history value, the anchor of the Markov processes

    def bic(self, n: int) -> float:
        """The Bayesian information criterion over ``n`` observations."""
        return self.n_params * math.log(n) - 2.0 * self.loglik

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size,) draws of the next value under this fit (unquantised)."""
        p = self.params
        eps = rng.standard_normal(size)
        if self.process == "pure_normal":
            return p["mean"] + p["predictive_sigma"] * eps
        if self.process == "progressive_normal":
            return self.last + p["sigma"] * eps
        if self.process == "gbm":
            return self.last * np.exp(p["drift"] + p["predictive_sigma"] * eps)
        n = np.minimum(rng.poisson(p["lambda"], size), _MAX_JUMPS)
        jumps = n * p["jump_mu"] + np.sqrt(n) * p["jump_sigma"] * rng.standard_normal(size)
        return self.last * np.exp(p["drift"] + p["sigma"] * eps + jumps)


@dataclass(frozen=True)
class Prediction:
    """The predictive distribution of a type's current value: a BIC-weighted mixture of fits."""

    fits: tuple[ProcessFit, ...]
    weights: np.ndarray  # (len(fits),) sums to 1

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """(size,) draws of the current value (unquantised)."""
        which = rng.choice(len(self.fits), size=size, p=self.weights)
        out = np.empty(size)
        for j, fit in enumerate(self.fits):
            sel = which == j
            if sel.any():
                out[sel] = fit.sample(rng, int(sel.sum()))
        return out

    def weight_of(self, process: str) -> float:
        """The mixture weight of ``process`` (0 if it could not be fitted)."""
        return float(
            sum(w for f, w in zip(self.fits, self.weights, strict=True) if f.process == process)
        )


def _normal_loglik(
    r: np.ndarray | float, mu: np.ndarray | float, sigma: np.ndarray | float
) -> np.ndarray:
    z = (r - mu) / sigma
    return -0.5 * (z * z + _LOG_2PI) - np.log(sigma)


def fit_pure_normal(x: np.ndarray) -> ProcessFit:
    """i.i.d. ``N(mean, sigma)``: sample mean and (MLE) standard deviation."""
    n = len(x)
    mean = float(x.mean())
    sigma = max(float(x.std()), _MIN_SIGMA)
    ll = float(_normal_loglik(x, mean, sigma).sum())
    # The predictive spread adds the uncertainty of the mean and undoes the MLE's bias.
    pred = sigma * math.sqrt((n + 1) / max(n - 1, 1))
    params = {"mean": mean, "sigma": sigma, "predictive_sigma": pred}
    return ProcessFit("pure_normal", params, ll, 2, float(x[-1]))


def fit_progressive_normal(x: np.ndarray) -> ProcessFit:
    """Random walk ``x_k ~ N(x_{k-1}, sigma)``; the level is fitted too (it equals ``x_0``)."""
    d = np.diff(x)
    sigma = max(math.sqrt(float((d * d).sum()) / len(x)), _MIN_SIGMA)
    ll = float(_normal_loglik(d, 0.0, sigma).sum() + _normal_loglik(0.0, 0.0, sigma))
    return ProcessFit("progressive_normal", {"sigma": sigma}, ll, 2, float(x[-1]))


def _log_returns(x: np.ndarray) -> np.ndarray | None:
    return np.diff(np.log(x)) if len(x) >= 3 and np.all(x > 0) else None


def fit_gbm(x: np.ndarray) -> ProcessFit | None:
    """Geometric Brownian motion: mean and spread of the log-returns; None unless all ``x > 0``.

    ``drift`` is the log-return mean ``mu - sigma^2 / 2``; ``mu`` is reported for comparison.
    """
    r = _log_returns(x)
    if r is None:
        return None
    drift = float(r.mean())
    sigma = max(float(r.std()), _MIN_LOG_SIGMA)
    jacobian = float(np.log(x).sum())
    ll = float(_normal_loglik(r, drift, sigma).sum() + _normal_loglik(0.0, 0.0, sigma)) - jacobian
    m = len(r)
    params = {
        "mu": drift + 0.5 * sigma**2,
        "sigma": sigma,
        "drift": drift,
        "predictive_sigma": sigma * math.sqrt((m + 1) / max(m - 1, 1)),
    }
    return ProcessFit("gbm", params, ll, 3, float(x[-1]))


def _merton_loglik(r: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(P,) log-likelihoods of the returns ``r`` (R,) under each parameter row of ``theta``.

    ``theta`` (P, 5): drift, sigma, lambda, jump_mu, jump_sigma; jump counts 0..3, renormalised.
    """
    drift, sigma, lam, jmu, jsig = (theta[:, j, None, None] for j in range(5))
    n = np.arange(_MAX_JUMPS + 1)[None, None, :]
    log_pn = n * np.log(lam) - lam - np.array([math.lgamma(k + 1) for k in range(_MAX_JUMPS + 1)])
    log_pn = log_pn - np.logaddexp.reduce(log_pn, axis=-1, keepdims=True)
    sd = np.sqrt(sigma**2 + n * jsig**2)
    comp = log_pn + _normal_loglik(r[None, :, None], drift + n * jmu, sd)  # (P, R, J)
    return np.logaddexp.reduce(comp, axis=-1).sum(axis=-1)


def fit_merton(x: np.ndarray, sweeps: int = 4) -> ProcessFit | None:
    """Merton jump diffusion, approximate MLE; None unless all ``x > 0``.

    The likelihood of each log-return is a Poisson mixture over 0..3 jumps; it is maximised by
    coordinate ascent over bounded grids, starting from the GBM fit.
    """
    r = _log_returns(x)
    if r is None:
        return None
    sigma0 = max(float(r.std()), _MIN_LOG_SIGMA)
    grids = (
        float(np.median(r)) + sigma0 * np.linspace(-1.0, 1.0, 21),  # drift
        np.geomspace(_MIN_LOG_SIGMA * 4, max(2 * sigma0, 0.05), 21),  # sigma
        np.geomspace(0.01, 2.0, 17),  # lambda
        np.linspace(-0.5, 0.5, 21),  # jump_mu
        np.geomspace(0.02, 1.0, 17),  # jump_sigma
    )
    theta = np.array([float(r.mean()), sigma0, 0.1, 0.0, 0.2])
    best = float(_merton_loglik(r, theta[None])[0])
    for _ in range(sweeps):
        for j, grid in enumerate(grids):
            cand = np.repeat(theta[None], len(grid), axis=0)
            cand[:, j] = grid
            ll = _merton_loglik(r, cand)
            k = int(np.argmax(ll))
            if ll[k] > best:
                best, theta = float(ll[k]), cand[k]
    # The first return is free (the level is fitted): it sits at the mixture's mode, near drift.
    first = float(_merton_loglik(np.array([theta[0]]), theta[None])[0])
    ll_total = best + first - float(np.log(x).sum())
    drift, sigma, lam, jmu, jsig = (float(v) for v in theta)
    params = {
        "mu": drift + 0.5 * sigma**2,
        "sigma": sigma,
        "lambda": lam,
        "jump_mu": jmu,
        "jump_sigma": jsig,
        "drift": drift,
    }
    return ProcessFit("merton", params, ll_total, 6, float(x[-1]))


def fit_processes(x: np.ndarray) -> tuple[ProcessFit, ...]:
    """The fits of every process that can explain the history ``x`` (oldest first)."""
    x = np.asarray(x, np.float64)
    fits = [fit_pure_normal(x), fit_progressive_normal(x), fit_gbm(x), fit_merton(x)]
    return tuple(f for f in fits if f is not None)


def predict(x: np.ndarray) -> Prediction:
    """The predictive distribution of the value that follows the history ``x`` (oldest first)."""
    fits = fit_processes(x)
    bic = np.array([f.bic(len(x)) for f in fits])
    w = np.exp(-0.5 * (bic - bic.min()))
    return Prediction(fits, w / w.sum())


def sample_scenarios(
    layout: Layout,
    predictions: list[Prediction],
    known: np.ndarray,
    known_values: np.ndarray,
    item_types: np.ndarray,
    rng: np.random.Generator,
    k: int,
) -> np.ndarray:
    """(k', NUM_TYPES) scenarios of the current values; k' = 1 when no present type is unknown.

    Revealed values stay fixed; unknown ones are drawn from their predictions and kept only if
    the map could have been generated with them: the items sum to at least the goal, and for the
    ``unbalanced`` scheme one present type (the jackpot, uniform over the unknown ones: a
    revealed jackpot would have ended the episode) is worth ``U(jackpot)`` while the others sum
    below the goal. If too few draws pass, the rest are taken unconditioned.
    """
    base = np.where(known, known_values, 0.0).astype(np.float64)
    present = np.unique(item_types)
    unknown = present[~known[present]]
    if len(unknown) == 0:
        return base[None]
    goal = layout.goal_score
    counts = np.bincount(item_types, minlength=NUM_TYPES).astype(np.float64)
    unbalanced = layout.value_scheme == "unbalanced"
    if unbalanced:
        # The jackpot is uniform over the unknown present types: stratify it, so that the
        # scenarios weigh every candidate exactly alike and equal options tie exactly.
        k = max(len(unknown), k - k % len(unknown))
    accepted: list[np.ndarray] = []
    n_ok = 0
    last = base[None]
    for _ in range(16):
        batch = 4 * k
        rows = np.arange(batch)
        vals = np.repeat(base[None], batch, axis=0)
        for t in unknown:
            vals[:, t] = predictions[t].sample(rng, batch)
        ok = np.ones(batch, bool)
        if unbalanced:
            jackpot = unknown[rows % len(unknown)]
            vals[rows, jackpot] = rng.uniform(*layout.jackpot, size=batch)
            vals = quantise(vals)
            per_type = vals * counts
            others = per_type.sum(axis=1) - per_type[rows, jackpot]
            ok &= (vals[rows, jackpot] >= goal) & (others < goal)
        else:
            vals = quantise(vals)
        ok &= (vals * counts).sum(axis=1) >= goal
        accepted.append(vals[ok])
        n_ok += int(ok.sum())
        last = vals
        if n_ok >= k:
            break
    out = np.concatenate(accepted)[:k]
    if len(out) < k:
        out = np.concatenate([out, last[: k - len(out)]])
    return out
