"""The compiled PCG64 streams of the map generator give numpy's ``Generator`` draws to the bit."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from benchmark.maps import stream_kernels as kernels

SEEDS = [
    *(0, 1, 2, 12345, 2**32 - 1, 2**32, 2**62 + 3, 2**63 - 1),
    *np.random.default_rng(0).integers(0, 2**63 - 1, 40, dtype=np.int64).tolist(),
]


def _streams(seeds: list[int]) -> np.ndarray:
    streams = np.zeros((len(seeds), 6), np.uint64)
    kernels.seed_streams(np.array(seeds, np.int64), streams)
    return streams


@numba.njit
def _draws(st, tables, lam, ints, bound, uniforms, normals, counts, tail):
    # In the generator's kinds of calls, one after another on one stream.
    ki, wi, fi = tables
    for i in range(ints.shape[0]):
        ints[i] = kernels.bounded(st, bound)
    for i in range(uniforms.shape[0]):
        uniforms[i] = 8.0 + 24.0 * kernels.next_double(st)
    for i in range(normals.shape[0]):
        normals[i] = kernels.normal(st, ki, wi, fi)
    for i in range(counts.shape[0]):
        counts[i] = kernels.poisson(st, lam, math.exp(-lam))
    for i in range(tail.shape[0]):
        tail[i] = kernels.bounded(st, 2)


def test_seed_streams__are_pcg64_of_the_seed():
    for seed, st in zip(SEEDS, _streams(SEEDS), strict=True):
        state = np.random.PCG64(seed).state
        s, inc = state["state"]["state"], state["state"]["inc"]
        assert st.tolist() == [s >> 64, s % 2**64, inc >> 64, inc % 2**64, 0, 0], seed


@pytest.mark.parametrize("lam", [0.0, 0.3, 3.0, 12.0, 40.0])  # both Poisson algorithms
def test_draws__equal_numpy_generator_draws_and_leave_its_state(lam):
    tables = kernels.ziggurat_tables()
    for seed, st in zip(SEEDS, _streams(SEEDS), strict=True):
        bound = seed % 7  # integers(bound + 1); bound 0 draws nothing
        rng = np.random.Generator(np.random.PCG64(seed))
        want = (
            rng.integers(bound + 1, size=9),  # odd: a 32-bit half stays buffered
            rng.uniform(8, 32, size=5),
            rng.standard_normal(2000),  # some from the ziggurat's tail and wedges
            rng.poisson(lam, 30),
            rng.integers(3, size=3),
        )
        got = (
            np.empty(9, np.int64),
            np.empty(5),
            np.empty(2000),
            np.empty(30, np.int64),
            np.empty(3, np.int64),
        )
        _draws(st, tables, lam, got[0], bound, *got[1:])
        for a, b in zip(got, want, strict=True):
            assert np.array_equal(a, b), seed
        state = rng.bit_generator.state
        assert st[1] == state["state"]["state"] % 2**64
        assert (st[4], st[5]) == (state["has_uint32"], state["uinteger"])
