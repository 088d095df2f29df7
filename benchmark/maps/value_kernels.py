"""The compiled loops of the value processes' formulas, loaded by
:func:`benchmark.maps.values.process_values` on first use (so that reading a layout needs no
numba)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def values_before_exp(
    which, level, sigma, drift, cumulative, multiplicative, jump_mu, jump_sigma, eps, n_jumps, z,
    x, logs,
):  # fmt: skip
    # The normal processes' values go to x; the log-values of gbm and merton rows, in row order,
    # to logs. Each operation in the order the formulas give it, with no fused multiply-adds.
    m = 0
    for r in range(eps.shape[0]):
        p = which[r]
        acc = 0.0
        for k in range(eps.shape[1]):
            inc = sigma[p] * eps[r, k]
            if multiplicative[p]:
                # log(x_k / x_{k-1}) = mu - sigma^2/2 + sigma eps + sum of N ~ N(mu_J, sigma_J):
                # that sum is N(N mu_J, sqrt(N) sigma_J), and exactly 0 without jumps.
                n = n_jumps[r, k]
                g = (drift[p] + inc) + (n * jump_mu + (np.sqrt(n) * jump_sigma) * z[r, k])
                acc = g if k == 0 else acc + g
                logs[m, k] = acc
            elif cumulative[p]:
                acc = inc if k == 0 else acc + inc
                x[r, k] = level[r] + acc
            else:
                x[r, k] = level[r] + inc
        if multiplicative[p]:
            m += 1


@numba.njit(cache=True)
def values_after_exp(which, level, multiplicative, exp_logs, limit, quantum, x):
    m = 0
    for r in range(x.shape[0]):
        if multiplicative[which[r]]:
            for k in range(x.shape[1]):
                x[r, k] = level[r] * exp_logs[m, k]
            m += 1
        for k in range(x.shape[1]):
            v = min(max(x[r, k], -limit), limit)
            x[r, k] = np.rint(v * quantum) / quantum  # quantise()


__all__ = ["values_after_exp", "values_before_exp"]
