"""The map generator gives the same maps, bit for bit, as when the evaluation sets were made.

The digests below were computed with the original (pure numpy) generator: any change to what
``generate_map`` returns for any of these layouts and seeds fails here, loudly.
"""

from __future__ import annotations

import copy
import hashlib
import pickle
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from benchmark.constants import VALUE_LIMIT, VALUE_QUANTUM
from benchmark.maps.generator import Map, generate_map
from benchmark.maps.layouts import LAYOUT_NAMES, Layout, load_layout, parse_layout
from benchmark.maps.values import process_values
from tests.conftest import TINY

SEEDS = [*range(500), 2**31 - 1, 2**32 - 1, 2**32, 2**62 - 1, 2**63, 2**64 - 1, 2**64, 2**100]


MERTON = (
    ("mu", "0"),
    ("sigma", "0.08"),
    ("lambda", "0.3"),
    ("jump_mu", "0"),
    ("jump_sigma", "0.3"),
)


def _variant(base: str, *changes: tuple[str, str]) -> Layout:
    text = str(load_layout(base))
    for old, new in changes:
        assert old in text, old
        text = text.replace(old, new, 1)
    return parse_layout(text, source=f"{base}-variant")


def _layouts() -> dict[str, Layout]:
    lays = {name: load_layout(name) for name in LAYOUT_NAMES}
    lays["tiny"] = parse_layout(TINY, source="tiny.txt")  # one process, fixed start
    lays["maze_moved_items"] = _variant(
        "maze",
        ("random_item_values: true", "random_item_values: false"),
        ("random_item_positions: false", "random_item_positions: true"),
    )
    lays["cross_rejections"] = _variant("cross", ("level: 15 45", "level: 10 30"))
    lays["unbalanced_rejections"] = _variant("unbalanced_cross", ("level: 0 20", "level: 25 45"))
    lays["merton_gbm_big_lambda"] = _variant(
        "no_walls",
        ("processes: pure_normal progressive_normal gbm merton", "processes: merton gbm"),
        ("merton.lambda: 0.3", "merton.lambda: 12"),  # Poisson's other algorithm
        ("pure_normal.sigma: 6\n", ""),
        ("progressive_normal.sigma: 4\n", ""),
    )
    lays["fixed_start_two_processes"] = _variant(
        "maze",
        ("random_start: true", "random_start: false"),
        ("processes: pure_normal progressive_normal gbm merton", "processes: gbm pure_normal"),
        ("progressive_normal.sigma: 4\n", ""),
        *((f"merton.{p}: {v}\n", "") for p, v in MERTON),
    )
    return lays


def _digest(layout: Layout, seeds: list[int]) -> str:
    h = hashlib.sha256()
    for seed in seeds:
        m = generate_map(layout, seed)
        # repr() also pins the Python types of the scalars (int, not np.int64).
        h.update(repr((m.layout, m.layout_version, m.seed, m.start_cell, m.attempts)).encode())
        for a in (m.item_cells, m.item_types, m.processes, m.levels, m.history, m.values):
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


DIGESTS = {  # sha256 over seeds SEEDS, from the original generator
    "maze": "7405be513ac7ef96abe156be6e33ac8862a5de888e642139d570eb46621e2029",
    "no_walls": "bb97940829c41ac2348ad7f42c302c6089abaf01d696d9a73fe8d8f335fb50ea",
    "cross": "dd18213b5ec27c979a8f1f87246b5bcabbf3315c71145688eec53ee3d50e9e8d",
    "unbalanced_cross": "71c809fb5df69fce913e3c26826b846ff859becbed5a68695fbe2381eb373773",
    "tiny": "d5f5faa1624e8e48fb8c22b8f0b301c7976c064e21a69c21e5618fdadbae717e",
    "maze_moved_items": "d84b8657db4fd1a37d96a25cba7be8f5f2739ef1ca7b10a7a607fac6d1761aea",
    "cross_rejections": "5dc4cfa0746d2fb629f9a7037e6c6c709a7b6f38e6383d7b3ddc06423090a4ed",
    "unbalanced_rejections": "a8558cdf49dfb73bef7d357c00863f0fb305d669281c72a03c4a476350331ece",
    "merton_gbm_big_lambda": "397072be34c2ee87ac957a1c1fe6491d863d06c94de0cea23919c85629716731",
    "fixed_start_two_processes": "436c5ddae013763f794f55ebe59111fae52afaae9242f1dfc517839a9bfe5f6e",
}


@pytest.mark.parametrize("name", list(DIGESTS))
def test_generate_map__matches_the_original_generator_bit_for_bit(name):
    assert _digest(_layouts()[name], SEEDS) == DIGESTS[name]


def test_generate_map__arrays_are_read_only_and_round_trip():
    for name, layout in _layouts().items():
        for seed in (0, 1, 2**62 - 1):
            m = generate_map(layout, seed)
            for a in (m.item_cells, m.levels, m.history, m.values):
                assert not a.flags.writeable, name
            assert Map.from_dict(m.to_dict()) == m
            assert m == generate_map(layout, seed)


def test_generate_map__refuses_a_negative_or_non_integer_seed():
    with pytest.raises(ValueError, match="seed must be >= 0"):
        generate_map(load_layout("maze"), -1)
    for bad in (1.5, "3", True, None):
        with pytest.raises(TypeError, match="seed must be an integer"):
            generate_map(load_layout("maze"), bad)


def test_generate_map__threads_get_the_same_maps():
    layout = load_layout("unbalanced_cross")
    seeds = range(3000)
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda s: generate_map(layout, s), seeds))
    assert threaded == [generate_map(layout, s) for s in seeds]


def test_generate_map__numpy_integer_seeds_and_a_copied_layout():
    layout = load_layout("maze")
    m = generate_map(layout, 12345)
    assert generate_map(layout, np.int64(12345)) == m
    assert generate_map(layout, np.uint64(12345)).seed == 12345
    for other in (pickle.loads(pickle.dumps(layout)), copy.deepcopy(layout)):
        assert generate_map(other, 12345) == m


def test_process_values__a_row_is_the_same_alone_or_among_others():
    # The batched generator computes every (map, type) row in one call; the formulas must not
    # depend on the company a row keeps.
    layout = load_layout("no_walls")
    processes = layout.value_processes
    rng = np.random.default_rng(7)
    rows, length = 40, 11
    which = rng.integers(len(processes.names), size=rows)
    level = rng.uniform(5, 40, rows)
    eps = rng.standard_normal((rows, length))
    n_jumps = np.where(which[:, None] == processes.merton, rng.poisson(0.5, (rows, length)), 0)
    z = np.where(which[:, None] == processes.merton, rng.standard_normal((rows, length)), 0.0)
    together = process_values(processes, which, level, eps, n_jumps, z)
    for r in range(rows):
        s = slice(r, r + 1)
        alone = process_values(processes, which[s], level[s], eps[s], n_jumps[s], z[s])
        assert np.array_equal(alone[0], together[r])
    assert np.all(together * VALUE_QUANTUM == np.round(together * VALUE_QUANTUM))  # quantised
    assert np.all(np.abs(together) <= VALUE_LIMIT)
    pure = which == processes.names.index("pure_normal")  # x = level + sigma * eps, written out
    sigma = layout.process_params("pure_normal")["sigma"]
    expected = np.round((level[pure, None] + sigma * eps[pure]) * VALUE_QUANTUM) / VALUE_QUANTUM
    assert np.array_equal(together[pure], expected)
