"""The map generator: one layout and one seed give one map (start, items, histories, values)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from benchmark.constants import NUM_TYPES, VALUE_LIMIT, VALUE_QUANTUM
from benchmark.layouts import Layout
from benchmark.values import PROCESSES, quantise, sample_sequence

MAX_ATTEMPTS = 10_000
FIXED_VALUE_SEED = 0  # the value stream of layouts with random_item_values: false


@dataclass(frozen=True, eq=False)
class Map:
    """Everything one episode's world is. ``values`` is hidden from the agent."""

    layout: str  # layout name
    layout_version: int
    seed: int
    start_cell: int
    item_cells: np.ndarray  # (num_items,) int64: flat cells
    item_types: np.ndarray  # (num_items,) int64
    processes: np.ndarray  # (NUM_TYPES,) int64: index into values.PROCESSES
    levels: np.ndarray  # (NUM_TYPES,) float64
    history: np.ndarray  # (NUM_TYPES, history_length) float64, oldest first
    values: np.ndarray  # (NUM_TYPES,) float64: hidden current values
    attempts: int  # value draws rejected before this one, plus one

    def item_values(self) -> np.ndarray:
        """(num_items,) the current value of each item."""
        return self.values[self.item_types]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; floats round-trip exactly."""
        return {
            "layout": self.layout,
            "layout_version": self.layout_version,
            "seed": self.seed,
            "start_cell": self.start_cell,
            "item_cells": self.item_cells.tolist(),
            "item_types": self.item_types.tolist(),
            "processes": [PROCESSES[p] for p in self.processes],
            "levels": self.levels.tolist(),
            "history": self.history.tolist(),
            "values": self.values.tolist(),
            "attempts": self.attempts,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Map:
        return cls(
            layout=d["layout"],
            layout_version=int(d["layout_version"]),
            seed=int(d["seed"]),
            start_cell=int(d["start_cell"]),
            item_cells=np.asarray(d["item_cells"], dtype=np.int64),
            item_types=np.asarray(d["item_types"], dtype=np.int64),
            processes=np.asarray([PROCESSES.index(p) for p in d["processes"]], dtype=np.int64),
            levels=np.asarray(d["levels"], dtype=np.float64),
            history=np.asarray(d["history"], dtype=np.float64),
            values=np.asarray(d["values"], dtype=np.float64),
            attempts=int(d["attempts"]),
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Map) and self.to_dict() == other.to_dict()


def generate_map(layout: Layout, seed: int) -> Map:
    """The map of ``seed``: a PCG64 stream drawn in a fixed order, resampled until feasible.

    Feasible means the items on the board sum to at least the goal score, so that collecting
    everything, as the greedy expert does, succeeds. For ``unbalanced`` layouts, moreover, one
    present type drawn at random (the jackpot) is worth ``U(jackpot) >= goal`` while the items of
    all other types together stay below the goal; the histories are drawn as usual, so they do
    not tell which type is the jackpot.

    :func:`_generate_reference` defines the map in numpy calls. For layouts without random item
    positions (the built-in ones) the same draws run compiled, on an exact replica of numpy's
    seeding, PCG64 stream and samplers: the same maps to the bit, at a fraction of the cost.
    """
    plan = layout.__dict__.get("_map_plan")  # cached on the (frozen) layout, as its board is
    if plan is None:
        plan = layout.__dict__["_map_plan"] = _Plan.make(layout)
    if plan.compiled and (type(seed) is int or isinstance(seed, np.integer)) and 0 <= seed < 2**64:
        return plan.generate(layout, int(seed))
    return _generate_reference(layout, seed)


def _generate_reference(layout: Layout, seed: int) -> Map:
    """:func:`generate_map` in numpy calls: the definition of every map, and the path of the
    layouts and seeds that the compiled path does not cover."""
    if seed < 0:
        raise ValueError(f"map seed must be >= 0, got {seed}")
    rng = np.random.Generator(np.random.PCG64(seed))
    board = layout.board
    start = int(rng.choice(board.free_cells)) if layout.random_start else board.start_cell
    item_cells = board.item_cells
    if layout.random_item_positions:
        candidates = np.setdiff1d(np.union1d(board.free_cells, board.item_cells), [start])
        item_cells = np.sort(rng.choice(candidates, size=board.num_items, replace=False))
    item_types = board.item_types
    value_rng = (
        rng if layout.random_item_values else np.random.Generator(np.random.PCG64(FIXED_VALUE_SEED))
    )
    h = layout.history_length
    present = np.unique(item_types)
    for attempt in range(1, MAX_ATTEMPTS + 1):  # noqa: B007 (kept as the attempts count)
        procs = value_rng.integers(len(layout.processes), size=NUM_TYPES)
        levels = quantise(value_rng.uniform(*layout.level, size=NUM_TYPES))
        seqs = np.stack(
            [
                sample_sequence(
                    value_rng,
                    layout.processes[p],
                    float(levels[t]),
                    layout.process_params(layout.processes[p]),
                    h + 1,
                )
                for t, p in enumerate(procs)
            ]
        )
        history, values = seqs[:, :h], seqs[:, h].copy()
        if layout.value_scheme == "unbalanced":
            jackpot = int(value_rng.choice(present))
            values[jackpot] = quantise(value_rng.uniform(*layout.jackpot))
            others = values[item_types[item_types != jackpot]].sum()
            feasible = values[jackpot] >= layout.goal_score > others
        else:
            feasible = True
        feasible = feasible and values[item_types].sum() >= layout.goal_score
        if feasible:
            break
    else:
        raise RuntimeError(
            f"{layout.source}: no feasible values in {MAX_ATTEMPTS} draws for seed {seed}; "
            "raise 'level' or lower 'goal_score'"
        )
    global_procs = np.array([PROCESSES.index(layout.processes[p]) for p in procs], dtype=np.int64)
    for arr in (item_cells, history, values, levels):
        arr.setflags(write=False)
    return Map(
        layout=layout.name,
        layout_version=layout.version,
        seed=int(seed),
        start_cell=start,
        item_cells=np.asarray(item_cells, dtype=np.int64),
        item_types=item_types,
        processes=global_procs,
        levels=levels,
        history=history,
        values=values,
        attempts=attempt,
    )


# --------------------------------------------------------------------------------------------
# The compiled path: numpy's seeding, PCG64 stream and samplers, replicated draw for draw.
#
# numpy defines each step (numpy/random: bit_generator.pyx, _pcg64.pyx, _bounded_integers.pyx,
# src/distributions/distributions.c): ``SeedSequence(seed).generate_state(4, uint64)`` seeds
# PCG64 (128-bit LCG, XSL-RR output); ``integers(n)`` is Lemire's bounded draw on 32-bit halves
# of the stream, the spare half kept for the next 32-bit draw; ``uniform(lo, hi)`` is
# ``lo + (hi - lo) * (u64 >> 11) / 2**53``; ``standard_normal`` is the 256-layer ziggurat;
# ``poisson(lam)`` for ``0 < lam < 10`` multiplies uniforms while above ``exp(-lam)``; a choice
# from k elements is ``integers(k)``. Consecutive calls continue one stream, so the draws of one
# attempt run in one compiled loop in the reference's order. The value processes then use only
# IEEE arithmetic in the reference's order (exact, compiled or not; no contraction into FMAs),
# except ``exp``, which numpy computes with its own SIMD routine: that one stays numpy's, called
# between the two compiled halves of an attempt. The ziggurat's and Poisson's own ``exp`` and
# ``log1p`` are the C library's, in numpy as here.

try:  # numpy's ziggurat tables, as numba's replica of numpy's samplers carries them
    from numba.np.random._constants import fi_double as _FI
    from numba.np.random._constants import ki_double as _KI
    from numba.np.random._constants import wi_double as _WI
    from numba.np.random._constants import ziggurat_nor_inv_r as _NOR_INV_R
    from numba.np.random._constants import ziggurat_nor_r as _NOR_R

    _HAVE_TABLES = True
except ImportError:  # pragma: no cover - the compiled path then stays off
    _FI = _WI = np.zeros(256)
    _KI = np.zeros(256, np.uint64)
    _NOR_R = _NOR_INV_R = 0.0
    _HAVE_TABLES = False

_U = np.uint64
_ZERO, _ONE = _U(0), _U(1)
_U32 = _U(0xFFFFFFFF)
_S8, _S11, _S16, _S32, _S58, _M63 = _U(8), _U(11), _U(16), _U(32), _U(58), _U(63)
_BYTE, _MANTISSA = _U(0xFF), _U(0x000FFFFFFFFFFFFF)
_PCG_MULT_HI, _PCG_MULT_LO = _U(0x2360ED051FC65DA4), _U(0x4385DF649FCCF645)
# SeedSequence's hash constants (numpy/random/bit_generator.pyx)
_INIT_A, _MULT_A = _U(0x43B0D7E5), _U(0x931E8875)
_INIT_B, _MULT_B = _U(0x8B51F9DD), _U(0x58F38DED)
_MIX_MULT_L, _MIX_MULT_R = _U(0xCA01F9DD), _U(0x4973F715)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53
_QUANTUM = float(VALUE_QUANTUM)
_LIMIT = float(VALUE_LIMIT)
_PURE, _PROGRESSIVE, _GBM, _MERTON = (PROCESSES.index(p) for p in PROCESSES)
_STATE_WORDS = 6  # state high, low, increment high, low, has a spare 32 bits, the spare 32 bits


@numba.njit(cache=True)
def _mulhi(a, b):
    """The high 64 bits of the 128-bit product of two uint64."""
    a0, a1, b0, b1 = a & _U32, a >> _S32, b & _U32, b >> _S32
    p00, p01, p10 = a0 * b0, a0 * b1, a1 * b0
    mid = (p00 >> _S32) + (p01 & _U32) + (p10 & _U32)
    return a1 * b1 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)


@numba.njit(cache=True)
def _pcg_step(st):
    """state = state * MULT + inc, mod 2**128."""
    hi, lo = st[0], st[1]
    prod_lo = lo * _PCG_MULT_LO
    prod_hi = _mulhi(lo, _PCG_MULT_LO) + lo * _PCG_MULT_HI + hi * _PCG_MULT_LO
    new_lo = prod_lo + st[3]
    st[0] = prod_hi + st[2] + (_ONE if new_lo < prod_lo else _ZERO)
    st[1] = new_lo


@numba.njit(cache=True)
def _hashmix(value, hash_const):
    value = (value ^ hash_const) & _U32
    hash_const = (hash_const * _MULT_A) & _U32
    value = (value * hash_const) & _U32
    return value ^ (value >> _S16), hash_const


@numba.njit(cache=True)
def _seed(lo32, hi32, st):
    """``st`` := the state of ``PCG64(seed)``, ``seed = hi32 * 2**32 + lo32 < 2**64``."""
    n_words = 1 if hi32 == 0 else 2  # SeedSequence's entropy: 32-bit words, low first
    words = (_U(lo32), _U(hi32))
    pool = np.empty(4, np.uint64)
    h = _INIT_A
    for i in range(4):
        pool[i], h = _hashmix(words[i] if i < n_words else _ZERO, h)
    for i_src in range(4):
        for i_dst in range(4):
            if i_src != i_dst:
                y, h = _hashmix(pool[i_src], h)
                r = (_MIX_MULT_L * pool[i_dst] - _MIX_MULT_R * y) & _U32
                pool[i_dst] = r ^ (r >> _S16)
    out = np.empty(8, np.uint64)  # generate_state(4, uint64): 8 words, pairs little-endian
    h = _INIT_B
    for i in range(8):
        v = (pool[i % 4] ^ h) & _U32
        h = (h * _MULT_B) & _U32
        v = (v * h) & _U32
        out[i] = v ^ (v >> _S16)
    init_hi, init_lo = out[0] | (out[1] << _S32), out[2] | (out[3] << _S32)
    seq_hi, seq_lo = out[4] | (out[5] << _S32), out[6] | (out[7] << _S32)
    # pcg_setseq_128_srandom_r: inc = 2 * initseq + 1; step; state += initstate; step.
    st[0], st[1] = _ZERO, _ZERO
    st[2] = (seq_hi << _ONE) | (seq_lo >> _M63)
    st[3] = (seq_lo << _ONE) | _ONE
    _pcg_step(st)
    lo = st[1] + init_lo
    st[0] = st[0] + init_hi + (_ONE if lo < init_lo else _ZERO)
    st[1] = lo
    _pcg_step(st)
    st[4], st[5] = _ZERO, _ZERO


@numba.njit(cache=True)
def _next64(st):
    _pcg_step(st)
    x = st[0] ^ st[1]
    rot = st[0] >> _S58
    return (x >> rot) | (x << ((_ZERO - rot) & _M63))


@numba.njit(cache=True)
def _next32(st):
    if st[4] != _ZERO:
        st[4] = _ZERO
        return st[5]
    x = _next64(st)
    st[4], st[5] = _ONE, x >> _S32
    return x & _U32


@numba.njit(cache=True)
def _next_double(st):
    return np.float64(_next64(st) >> _S11) * _TO_UNIT


@numba.njit(cache=True)
def _bounded(st, rng):
    """numpy's integers(0, rng + 1) for 0 <= rng < 2**32 - 1: no draw when rng is 0."""
    if rng == 0:
        return np.int64(0)
    r = _U(rng)
    excl = r + _ONE
    m = _next32(st) * excl
    leftover = m & _U32
    if leftover < excl:
        threshold = (_U32 - r) % excl
        while leftover < threshold:
            m = _next32(st) * excl
            leftover = m & _U32
    return np.int64(m >> _S32)


@numba.njit(cache=True)
def _normal(st):
    """numpy's random_standard_normal."""
    while True:
        r = _next64(st)
        idx = np.int64(r & _BYTE)
        r = r >> _S8
        rabs = (r >> _ONE) & _MANTISSA
        x = np.float64(rabs) * _WI[idx]
        if r & _ONE:
            x = -x
        if rabs < _KI[idx]:
            return x
        if idx == 0:
            while True:
                xx = -_NOR_INV_R * math.log1p(-_next_double(st))
                yy = -math.log1p(-_next_double(st))
                if yy + yy > xx * xx:
                    if (rabs >> _S8) & _ONE:
                        return -(_NOR_R + xx)
                    return _NOR_R + xx
        else:
            if (_FI[idx - 1] - _FI[idx]) * _next_double(st) + _FI[idx] < math.exp(-0.5 * x * x):
                return x


@numba.njit(cache=True)
def _poisson(st, enlam):
    """numpy's random_poisson_mult (0 < lam < 10), given exp(-lam)."""
    n = 0
    prod = 1.0
    while True:
        prod *= _next_double(st)
        if prod > enlam:
            n += 1
        else:
            return n


@numba.njit(cache=True)
def _quantise(x):
    return np.rint(x * _QUANTUM) / _QUANTUM


@numba.njit(cache=True)
def _clip_quantise(x):
    """quantise(np.clip(x, -VALUE_LIMIT, VALUE_LIMIT)), NaN kept as numpy keeps it."""
    if not np.isnan(x):
        if not x > -_LIMIT:
            x = -_LIMIT
        if not x < _LIMIT:
            x = _LIMIT
    return _quantise(x)


@numba.njit(cache=True)
def _begin(lo32, hi32, st, free_cells, random_start, start_cell, random_values):
    """Seed the stream of the map seed, draw the start; re-seed for fixed values."""
    _seed(lo32, hi32, st)
    start = start_cell
    if random_start:  # rng.choice(free_cells)
        start = free_cells[_bounded(st, free_cells.shape[0] - 1)]
    if not random_values:
        _seed(FIXED_VALUE_SEED, 0, st)
    return start


@numba.njit(cache=True)
def _attempt(st, kinds, params, ranges, present, procs, levels, seqs, expo, rows):
    """Every draw of one attempt, in the reference's order. Pure and progressive normal rows of
    ``seqs`` come out final; the ``k`` GBM and Merton rows leave their exponents (cumulated log
    steps) in ``expo[:k]`` for numpy's exp, their types in ``rows[:k]``. Returns ``(k, jackpot,
    jackpot value)``, the jackpot -1 for a standard layout."""
    n_types, length = seqs.shape
    for t in range(n_types):  # integers(len(processes), size=NUM_TYPES)
        procs[t] = _bounded(st, kinds.shape[0] - 1)
    for t in range(n_types):  # quantise(uniform(*level, size=NUM_TYPES))
        levels[t] = _quantise(ranges[0] + ranges[1] * _next_double(st))
    k = 0
    for t in range(n_types):  # sample_sequence, type by type
        p = procs[t]
        kind, sigma, drift, level = kinds[p], params[p, 0], params[p, 1], levels[t]
        row = seqs[t]
        if kind == _PURE:  # level + sigma * eps
            for i in range(length):
                row[i] = _clip_quantise(level + sigma * _normal(st))
            continue
        if kind == _PROGRESSIVE:  # level + cumsum(sigma * eps)
            c = 0.0
            for i in range(length):
                d = sigma * _normal(st)
                c = d if i == 0 else c + d
                row[i] = _clip_quantise(level + c)
            continue
        ex = expo[k]
        rows[k] = t
        k += 1
        if kind == _GBM:  # cumsum(mu - sigma**2 / 2 + sigma * eps)
            c = 0.0
            for i in range(length):
                d = drift + sigma * _normal(st)
                c = d if i == 0 else c + d
                ex[i] = c
            continue
        # Merton: eps, then poisson(lambda, length), then the jumps' normals.
        for i in range(length):
            ex[i] = sigma * _normal(st)
        lam = params[p, 2]
        for i in range(length):  # numpy draws nothing for lam == 0
            row[i] = np.float64(_poisson(st, math.exp(-lam))) if lam != 0.0 else 0.0
        jump_mu, jump_sigma = params[p, 3], params[p, 4]
        c = 0.0
        for i in range(length):
            n = row[i]
            jump = n * jump_mu + (math.sqrt(n) * jump_sigma) * _normal(st)
            d = (drift + ex[i]) + jump
            c = d if i == 0 else c + d
            ex[i] = c
    jackpot, jackpot_value = -1, 0.0
    if present.shape[0]:  # unbalanced: choice(present), then quantise(uniform(*jackpot))
        jackpot = present[_bounded(st, present.shape[0] - 1)]
        jackpot_value = _quantise(ranges[2] + ranges[3] * _next_double(st))
    return k, jackpot, jackpot_value


@numba.njit(cache=True)
def _finish(e, rows, levels, seqs, values, item_types, jackpot, jackpot_value, goal):
    """The GBM and Merton rows from numpy's ``e = exp(expo[:k])``; the values; feasible?"""
    n_types, length = seqs.shape
    for j in range(e.shape[0]):
        t = rows[j]
        level = levels[t]
        for i in range(length):
            seqs[t, i] = _clip_quantise(level * e[j, i])
    for t in range(n_types):
        values[t] = seqs[t, length - 1]
    # Values are multiples of 1/VALUE_QUANTUM below 2**14: these sums are exact in any order.
    feasible = True
    if jackpot >= 0:
        values[jackpot] = jackpot_value
        others = 0.0
        for i in range(item_types.shape[0]):
            if item_types[i] != jackpot:
                others += values[item_types[i]]
        feasible = values[jackpot] >= goal and goal > others
    if feasible:
        total = 0.0
        for i in range(item_types.shape[0]):
            total += values[item_types[i]]
        feasible = total >= goal
    return feasible


class _Plan:
    """A layout's constants for the compiled path, or ``compiled = False`` for the reference."""

    compiled = False

    def __reduce__(self) -> tuple:
        return (_no_plan, ())  # a pickled or copied layout builds (and checks) its own

    @classmethod
    def make(cls, layout: Layout) -> _Plan:
        plan = cls()
        try:
            plan._build(layout)
        except (KeyError, ValueError, TypeError, OverflowError):
            return cls()  # the reference path raises what it raises
        if plan.compiled and not plan._agrees(layout):
            warnings.warn(  # pragma: no cover - a numpy whose samplers changed
                "benchmark.generator: the compiled map generator disagrees with numpy here; "
                "using the reference path",
                RuntimeWarning,
                stacklevel=3,
            )
            plan.compiled = False
        return plan

    def _build(self, layout: Layout) -> None:
        board = layout.board
        names = layout.processes
        if not _HAVE_TABLES or layout.random_item_positions or not names:
            return
        params = np.zeros((len(names), 5))
        for p, name in enumerate(names):
            par = layout.process_params(name)
            sigma = float(par["sigma"])
            params[p, 0] = sigma
            if name in ("gbm", "merton"):
                params[p, 1] = par["mu"] - 0.5 * sigma**2  # as sample_sequence computes it
            if name == "merton":
                lam = float(par["lambda"])
                if not 0.0 <= lam < 10.0:  # numpy's other Poisson sampler, or an error
                    return
                params[p, 2:] = lam, par["jump_mu"], par["jump_sigma"]
        lo, hi = (float(x) for x in layout.level)
        ranges = [lo, hi - lo, 0.0, 0.0]
        self.unbalanced = layout.value_scheme == "unbalanced"
        if self.unbalanced:
            jlo, jhi = (float(x) for x in layout.jackpot)
            ranges[2:] = jlo, jhi - jlo
        if not all(math.isfinite(r) for r in ranges) or ranges[1] < 0 or ranges[3] < 0:
            return
        free = np.ascontiguousarray(board.free_cells, np.int64)
        if layout.random_start and not 0 < len(free) < 2**32:
            return
        self.kinds = np.array([PROCESSES.index(n) for n in names], np.int64)
        self.global_procs = self.kinds.copy()
        self.params, self.ranges = params, np.array(ranges)
        self.present = np.unique(board.item_types) if self.unbalanced else np.zeros(0, np.int64)
        self.free, self.random_start, self.start = free, bool(layout.random_start), board.start_cell
        self.random_values = bool(layout.random_item_values)
        self.item_cells, self.item_types = board.item_cells, board.item_types
        self.types_c = np.ascontiguousarray(board.item_types, np.int64)
        self.goal = float(layout.goal_score)
        self.shape = (NUM_TYPES, layout.history_length + 1)
        self.compiled = True

    def _agrees(self, layout: Layout) -> bool:
        """A few maps against the reference, as a guard against a numpy that draws otherwise."""
        for seed in (0, 1, 2, 2**40 + 3):
            try:
                ref = _generate_reference(layout, seed)
            except RuntimeError:  # no feasible values: the compiled path must find none either
                try:
                    self.generate(layout, seed)
                except RuntimeError:
                    return True  # (each further seed like this one would cost a second)
                return False
            if self.generate(layout, seed) != ref:
                return False
        return True

    def generate(self, layout: Layout, seed: int) -> Map:
        st = np.empty(_STATE_WORDS, np.uint64)
        start = _begin(
            seed & 0xFFFFFFFF,
            seed >> 32,
            st,
            self.free,
            self.random_start,
            self.start,
            self.random_values,
        )
        shape = self.shape
        procs, rows = np.empty(NUM_TYPES, np.int64), np.empty(NUM_TYPES, np.int64)
        levels, values = np.empty(NUM_TYPES), np.empty(NUM_TYPES)
        seqs, expo = np.empty(shape), np.empty(shape)
        kinds, params, ranges, present = self.kinds, self.params, self.ranges, self.present
        types, goal = self.types_c, self.goal
        for attempt in range(1, MAX_ATTEMPTS + 1):  # noqa: B007 (kept as the attempts count)
            k, jackpot, jackpot_value = _attempt(
                st, kinds, params, ranges, present, procs, levels, seqs, expo, rows
            )
            e = np.exp(expo[:k])  # numpy's exp, as sample_sequence's
            if _finish(e, rows, levels, seqs, values, types, jackpot, jackpot_value, goal):
                break
        else:
            raise RuntimeError(
                f"{layout.source}: no feasible values in {MAX_ATTEMPTS} draws for seed {seed}; "
                "raise 'level' or lower 'goal_score'"
            )
        history = seqs[:, : shape[1] - 1]
        for arr in (levels, history, values):
            arr.setflags(write=False)
        return Map(
            layout=layout.name,
            layout_version=layout.version,
            seed=seed,
            start_cell=start,
            item_cells=self.item_cells,
            item_types=self.item_types,
            processes=self.global_procs[procs],
            levels=levels,
            history=history,
            values=values,
            attempts=attempt,
        )


def _no_plan() -> None:
    return None
