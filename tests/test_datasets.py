"""The expert datasets: schema, determinism, replay, verify, download, export, the CLI.

Small builds (20 episodes) in temporary caches; downloads come from an HTTP server on
127.0.0.1 started here. Nothing contacts another address.
"""

from __future__ import annotations

import http.server
import json
import threading
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import benchmark  # noqa: F401 (registers the env ids)
from benchmark import datasets as D
from benchmark.cli.datasets import main as datasets_main
from benchmark.core.observation import observation_space
from benchmark.datasets import builder as datasets_build
from benchmark.datasets.builder import _chunks
from benchmark.datasets.spec import layout_of
from benchmark.experts import optimal_plan, optimal_plans
from benchmark.maps.generator import generate_map, generate_maps
from benchmark.maps.layouts import LAYOUT_NAMES

EPISODES = 20
STEPS0 = "steps/part-00000.parquet"  # the first (here the only) part of the step table
GREEDY = "recallgrid/maze/greedy-v0"
OPTIMAL = "recallgrid/maze/optimal-v0"


@pytest.fixture(autouse=True)
def _no_proxies(monkeypatch: pytest.MonkeyPatch) -> None:
    # requests would send 127.0.0.1 through a configured proxy otherwise.
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.delenv(D.URL_ENV, raising=False)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(cache, cards) with both maze datasets built at 20 episodes and their cards written."""
    root = tmp_path_factory.mktemp("built")
    cache, cards = root / "cache", root / "cards"
    for did in (GREEDY, OPTIMAL):
        D.build(did, EPISODES, cache, workers=1)
        D.write_cards(did, cache, cards)
    return cache, cards


@pytest.fixture(scope="module")
def parted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache with the greedy maze dataset built at 20 episodes in parts of 7 (three parts)."""
    cache = tmp_path_factory.mktemp("parted")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(datasets_build, "CHUNK_EPISODES", 7)
        D.build(GREEDY, EPISODES, cache, workers=1)
    return cache


def _meta(cache: Path, did: str) -> dict:
    return json.loads((D.dataset_dir(did, cache) / "metadata.json").read_text())


# ------------------------------------------------------------------------------------------
# ids and paths


def test_parse_id__known_and_unknown() -> None:
    assert len(D.DATASET_IDS) == 16  # 4 layouts x 2 experts x versions 0 and 1
    spec = D.parse_id("recallgrid/unbalanced_cross/optimal-v0")
    assert (spec.layout, spec.expert, spec.version) == ("unbalanced_cross", "optimal", 0)
    assert spec.folder == Path("unbalanced_cross/optimal-v0")
    assert spec.layout_key == "unbalanced_cross"
    assert D.parse_id("recallgrid/maze/greedy-v1").layout_key == "maze-v1"
    for bad in ("recallgrid/maze/greedy-v2", "maze/greedy-v0", "recallgrid/maze/random-v0"):
        with pytest.raises(D.DatasetError, match="unknown dataset"):
            D.parse_id(bad)
    assert D.resolve_ids("all") == list(D.DATASET_IDS)


def test_cache_root__env_var_overrides(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(D.CACHE_ENV, str(tmp_path))
    assert D.dataset_dir(GREEDY) == tmp_path / "datasets" / "maze" / "greedy-v0"
    monkeypatch.delenv(D.CACHE_ENV)
    assert D.cache_root() != tmp_path


# ------------------------------------------------------------------------------------------
# build


def test_build__step_table_schema(built: tuple[Path, Path]) -> None:
    ds = D.load(GREEDY, built[0])
    space = observation_space(ds.layout)
    expected = [
        "episode_id", "map_seed", "step", "observation", "action", "reward",
        "terminated", "truncated", "subgoal", "picked", "inventory",
    ]  # fmt: skip
    assert ds.steps.column_names == expected
    # The observation's keys are split: those a step changes in the step table, those fixed by
    # the map once per episode; both in the space's order, together every key of the space.
    assert sorted(D.STEP_KEYS + D.EPISODE_KEYS) == sorted(space.spaces)
    obs_type = ds.steps.schema.field("observation").type
    assert pa.types.is_struct(obs_type)
    assert [f.name for f in obs_type] == [k for k in space.spaces if k in D.STEP_KEYS]
    position = obs_type.field("position").type
    assert pa.types.is_fixed_size_list(position) and position.value_type == pa.int64()
    assert ds.episodes.column_names == [
        "episode_id", "seed", "length", "return", "success", "recalls", "optimal_length",
        "constant_observation", "final_observation",
    ]  # fmt: skip
    constant = ds.episodes.schema.field("constant_observation").type
    assert [f.name for f in constant] == [k for k in space.spaces if k in D.EPISODE_KEYS]
    walls = constant.field("walls").type
    assert pa.types.is_fixed_size_list(walls) and walls.list_size == ds.layout.board.rows
    assert pa.types.is_fixed_size_list(walls.value_type)
    final = ds.episodes.schema.field("final_observation").type
    assert [f.name for f in final] == [f.name for f in obs_type]
    # Loading gives every key for every step, and the final observations whole.
    observations = ds.step_arrays()["observation"]
    assert list(observations) == list(space.spaces)
    assert all(len(v) == ds.steps.num_rows for v in observations.values())
    assert list(ds.final_observations()) == list(space.spaces)
    assert ds.episodes.num_rows == EPISODES
    assert ds.steps.num_rows == sum(ds.episodes.column("length").to_pylist())
    # Rows are in (episode, step) order and seeds are the training seeds 0..n-1.
    ep = ds.steps.column("episode_id").to_numpy()
    st = ds.steps.column("step").to_numpy()
    assert np.all(np.diff(ep) >= 0) and np.all(
        st[1:][np.diff(ep) == 0] == st[:-1][np.diff(ep) == 0] + 1
    )
    assert ds.episodes.column("seed").to_pylist() == list(range(EPISODES))
    assert all(s in D.TRAIN_SEEDS for s in ds.steps.column("map_seed").to_pylist())


def test_build__observations_lie_in_the_space(built: tuple[Path, Path]) -> None:
    ds = D.load(OPTIMAL, built[0])
    space = ds.observation_space
    for episode in ds.iter_episodes([0, EPISODES - 1]):
        for k in range(len(episode)):
            obs = {key: v[k] for key, v in episode.observations.items()}
            assert space.contains(obs)
        assert space.contains(episode.final_observation)


def test_build__experts_scores_and_subgoals(built: tuple[Path, Path]) -> None:
    greedy, optimal = D.load(GREEDY, built[0]), D.load(OPTIMAL, built[0])
    g_len = greedy.episodes.column("length").to_numpy()
    o_len = optimal.episodes.column("length").to_numpy()
    np.testing.assert_array_equal(o_len, optimal.episodes.column("optimal_length").to_numpy())
    np.testing.assert_array_equal(o_len, greedy.episodes.column("optimal_length").to_numpy())
    assert np.all(g_len >= o_len)
    assert greedy.metadata["scores"]["success_rate"] == 1.0
    assert greedy.metadata["ref_max_score"] == optimal.metadata["scores"]["mean_return"]
    assert greedy.metadata["ref_min_score"] < greedy.metadata["scores"]["mean_return"]
    # The greedy expert's subgoal is the item it picks next; it never recalls.
    for ep in greedy.iter_episodes():
        assert not np.any(ep.actions == 4)
        picks = np.flatnonzero(ep.picked >= 0)
        assert np.all(ep.subgoals[picks] == ep.picked[picks])


def test_build__twice_gives_identical_checksums(built: tuple[Path, Path], tmp_path: Path) -> None:
    D.build(GREEDY, EPISODES, tmp_path, workers=1)
    a, b = _meta(built[0], GREEDY), _meta(tmp_path, GREEDY)
    assert list(a["files"]) == [STEPS0, "episodes/part-00000.parquet"]
    for name in a["files"]:
        assert a["files"][name]["content_sha256"] == b["files"][name]["content_sha256"]
        assert a["files"][name]["sha256"] == b["files"][name]["sha256"]


def test_build__parts_follow_the_episode_count_only(
    built: tuple[Path, Path], parted: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(datasets_build, "CHUNK_EPISODES", 7)
    D.build(GREEDY, EPISODES, tmp_path, workers=2)  # two worker processes, one part each
    a, b = _meta(parted, GREEDY), _meta(tmp_path, GREEDY)
    assert a["files"] == b["files"]  # the same bytes for any number of workers
    assert [n for n in a["files"]] == [
        *(f"steps/part-0000{k}.parquet" for k in range(3)),
        *(f"episodes/part-0000{k}.parquet" for k in range(3)),
    ]
    assert [e["first_episode"] for e in a["files"].values()] == [0, 7, 14] * 2
    assert a["tables"]["steps"]["parts"] == 3 and a["chunk_episodes"] == 7
    # Parts of another size hold the same table, scores and reference scores.
    whole, split = _meta(built[0], GREEDY), a
    assert whole["scores"] == split["scores"] and whole["ref_min_score"] == split["ref_min_score"]
    assert whole["ref_max_score"] == pytest.approx(split["ref_max_score"], rel=1e-12)
    assert D.load(GREEDY, parted).steps.equals(D.load(GREEDY, built[0]).steps)
    assert D.load(GREEDY, parted).episodes.equals(D.load(GREEDY, built[0]).episodes)
    assert D.verify(GREEDY, parted).ok
    assert _chunks(1000) == [(0, 7)] + [(k, 7) for k in range(7, 994, 7)] + [(994, 6)]
    monkeypatch.setattr(datasets_build, "CHUNK_EPISODES", 1000)
    assert _chunks(2500) == [(0, 1000), (1000, 1000), (2000, 500)]
    assert _chunks(1000) == [(0, 1000)]


def test_build__replaces_the_folder_whole_and_leaves_no_staging(
    built: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(datasets_build, "CHUNK_EPISODES", 7)
    D.build(GREEDY, EPISODES, tmp_path)
    monkeypatch.setattr(datasets_build, "CHUNK_EPISODES", 1000)
    folder = D.build(GREEDY, EPISODES, tmp_path)
    assert sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")) == [
        "README.md", "episodes", "episodes/part-00000.parquet", "metadata.json", "steps", STEPS0,
    ]  # fmt: skip
    assert sorted(p.name for p in folder.parent.iterdir()) == ["greedy-v0"]

    real = datasets_build._build_part

    def leaves_a_temporary(job: tuple) -> dict:
        (Path(job[-1]) / "steps" / ".part-00000.parquet.x.tmp").write_bytes(b"killed mid-write")
        return real(job)

    monkeypatch.setattr(datasets_build, "_build_part", leaves_a_temporary)
    D.build(GREEDY, EPISODES, tmp_path)  # the temporary of a killed, retried task is dropped
    assert sorted(p.name for p in (folder / "steps").iterdir()) == ["part-00000.parquet"]

    def fails(job: object) -> dict:
        raise RuntimeError("worker failed")

    monkeypatch.setattr(datasets_build, "_build_part", fails)
    with pytest.raises(RuntimeError, match="worker failed"):
        D.build(GREEDY, EPISODES, tmp_path)
    assert sorted(p.name for p in folder.parent.iterdir()) == ["greedy-v0"]
    assert D.verify(GREEDY, tmp_path, built[1]).ok  # the previous build is still there


@pytest.mark.parametrize("layout_name", LAYOUT_NAMES)
def test_generate_maps__the_maps_of_generate_map(layout_name: str) -> None:
    layout = layout_of(layout_name)
    seeds = [*range(300), 999_999, 123_456_789, 1_000_000_000]
    for seed, got in zip(seeds, generate_maps(layout, seeds), strict=True):
        ref = generate_map(layout, seed)
        assert got == ref and got.attempts == ref.attempts, seed
        assert not got.values.flags.writeable and not got.history.flags.writeable
    assert generate_maps(layout, []) == []


@pytest.mark.parametrize("layout_name", LAYOUT_NAMES)
def test_optimal_plans__the_plans_of_optimal_plan(layout_name: str) -> None:
    layout = layout_of(layout_name)
    maps = generate_maps(layout, range(150))
    plans = optimal_plans(layout, maps)
    for b, m in enumerate(maps):
        ref = optimal_plan(layout, m)
        n = int(plans.lengths[b])
        assert n == len(ref), m.seed
        np.testing.assert_array_equal(plans.actions[b, :n], ref.actions)
        np.testing.assert_array_equal(plans.picks[b, :n], ref.picks)
        np.testing.assert_array_equal(plans.subgoals[b, :n], D.plan_subgoals(ref.picks))
    threaded = optimal_plans(layout, maps, threads=3)
    for name in ("actions", "picks", "subgoals", "lengths"):
        np.testing.assert_array_equal(getattr(threaded, name), getattr(plans, name))
    # As a policy it plays what PlanPolicy of the plans' action lists plays.
    a = D.PlanPolicy.from_padded(plans.actions, plans.lengths, plans.subgoals)
    b = D.PlanPolicy(
        [plans.actions[i, :n] for i, n in enumerate(plans.lengths)],
        [plans.subgoals[i, :n] for i, n in enumerate(plans.lengths)],
    )
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.subgoals, b.subgoals)


def test_content_checksum__ignores_encoding_but_not_values(built: tuple[Path, Path]) -> None:
    ds = D.load(GREEDY, built[0])
    ref = D.content_checksum(ds.steps)
    rechunked = pa.concat_tables([ds.steps.slice(0, 5), ds.steps.slice(5)])
    assert D.content_checksum(rechunked) == ref
    rewards = ds.steps.column("reward").to_numpy().copy()
    rewards[3] += 0.5
    changed = ds.steps.set_column(5, "reward", pa.array(rewards))
    assert D.content_checksum(changed) != ref


# ------------------------------------------------------------------------------------------
# replay and verify


@pytest.mark.parametrize("did", [GREEDY, OPTIMAL])
def test_replay__env_reproduces_every_stored_episode(built: tuple[Path, Path], did: str) -> None:
    """Minari's reproducibility test: each stored seed and action list, through the env."""
    ds = D.load(did, built[0])
    env = gym.make(ds.metadata["env_spec"]["id"]).unwrapped
    for ep in ds.iter_episodes():
        obs, _ = env.reset(seed=ep.seed)
        for k, a in enumerate(ep.actions):
            for key, v in obs.items():
                np.testing.assert_array_equal(v, ep.observations[key][k], err_msg=key)
            obs, reward, terminated, truncated, info = env.step(int(a))
            assert reward == ep.rewards[k]
            assert terminated == ep.terminations[k] and truncated == ep.truncations[k]
            assert info["picked"] == ep.picked[k] and info["inventory"] == ep.inventory[k]
        for key, v in obs.items():
            np.testing.assert_array_equal(v, ep.final_observation[key], err_msg=key)
        assert terminated or truncated


def test_verify__passes_on_a_build(built: tuple[Path, Path]) -> None:
    for did in (GREEDY, OPTIMAL):
        rep = D.verify(did, built[0], built[1])
        assert rep.ok, rep.problems
        assert any("replayed 20 episodes" in c for c in rep.checks)


def test_verify__finds_altered_rewards(built: tuple[Path, Path], tmp_path: Path) -> None:
    D.build(GREEDY, EPISODES, tmp_path, workers=1)
    path = D.dataset_dir(GREEDY, tmp_path) / STEPS0
    table = pq.read_table(path)
    rewards = table.column("reward").to_numpy().copy()
    rewards[0] = 99.0
    pq.write_table(table.set_column(5, "reward", pa.array(rewards)), path)
    meta_path = path.parent.parent / "metadata.json"
    meta = json.loads(meta_path.read_text())
    meta["files"][STEPS0]["bytes"] = path.stat().st_size
    meta_path.write_text(json.dumps(meta))
    problems = " | ".join(D.verify(GREEDY, tmp_path, built[1]).problems)
    assert "SHA-256" in problems and "content checksum" in problems
    assert "replay differs" in problems and "reward" in problems


def test_load__truncated_or_corrupt_parquet_names_the_file(
    built: tuple[Path, Path], tmp_path: Path
) -> None:
    D.build(GREEDY, EPISODES, tmp_path, workers=1)
    path = D.dataset_dir(GREEDY, tmp_path) / STEPS0
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(D.DatasetError, match=r"steps/part-00000\.parquet.*truncated"):
        D.load(GREEDY, tmp_path)
    path.write_bytes(b"\0" * len(good))  # right size, garbage
    with pytest.raises(D.DatasetError, match=r"part-00000\.parquet: not a readable Parquet file"):
        D.load(GREEDY, tmp_path)
    rep = D.verify(GREEDY, tmp_path)
    assert not rep.ok and STEPS0 in rep.problems[0]
    path.write_bytes(good)
    (path.parent / "part-00001.parquet").write_bytes(good)  # a stray part: readers would read it
    problems = D.verify(GREEDY, tmp_path).problems
    assert (
        len(problems) == 1 and "not in metadata.json" in problems[0] and "part-00001" in problems[0]
    )


def test_load__an_old_single_file_cache_says_to_rebuild(
    built: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = D.dataset_dir(GREEDY, tmp_path)
    folder.mkdir(parents=True)
    new = D.dataset_dir(GREEDY, built[0])
    (folder / "steps.parquet").write_bytes((new / STEPS0).read_bytes())
    (folder / "episodes.parquet").write_bytes((new / "episodes/part-00000.parquet").read_bytes())
    meta = _meta(built[0], GREEDY)
    for key in ("storage", "tables"):
        del meta[key]
    meta["files"] = {"steps.parquet": {}, "episodes.parquet": {}}
    (folder / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(D.DatasetError, match=r"old single-file layout.*rebuild") as e:
        D.load(GREEDY, tmp_path)
    assert "\n" not in str(e.value) and "recallgrid datasets build" in str(e.value)
    cache = str(tmp_path)
    assert datasets_main(["--cache", cache, "verify", GREEDY]) == 1
    err = capsys.readouterr().err
    assert "old single-file layout" in err and "Traceback" not in err
    assert datasets_main(["--cache", cache, "list"]) == 0
    assert "old layout" in capsys.readouterr().out
    # get() rebuilds it (here: checked against the cards of the 20-episode build) in the layout
    got = D.get(GREEDY, None, tmp_path, built[1])
    assert got.source == "build" and not (folder / "steps.parquet").exists()
    assert D.verify(GREEDY, tmp_path, built[1]).ok


def test_load__missing_dataset_says_how_to_get_it(tmp_path: Path) -> None:
    with pytest.raises(D.DatasetError, match="recallgrid datasets build"):
        D.load(GREEDY, tmp_path)


# ------------------------------------------------------------------------------------------
# download from a local server


class _Server:
    """Serves ``files`` (name -> bytes) on 127.0.0.1 with Range support; names in ``drop`` are
    cut off half-way (after a full Content-Length) the first ``drop[name]`` times."""

    def __init__(self, files: dict[str, bytes], drop: dict[str, int] | None = None) -> None:
        self.files, self.drop = files, dict(drop or {})
        self.requests: list[tuple[str, str | None]] = []
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                name = self.path.rsplit("/", 1)[-1]
                rng = self.headers.get("Range")
                server.requests.append((name, rng))
                body = server.files.get(name)
                if body is None:
                    self.send_error(404)
                    return
                start = int(rng.split("=")[1].split("-")[0]) if rng else 0
                part = body[start:]
                self.send_response(206 if rng else 200)
                self.send_header("Content-Length", str(len(part)))
                if rng:
                    self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
                self.end_headers()
                if server.drop.get(name, 0) > 0:
                    server.drop[name] -= 1
                    self.wfile.write(part[: len(part) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(part)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/release"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> _Server:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def _assets(cache: Path, did: str) -> dict[str, bytes]:
    spec = D.parse_id(did)
    folder = D.dataset_dir(did, cache)
    return {spec.asset_name(f): (folder / f).read_bytes() for f in _meta(cache, did)["files"]}


@pytest.fixture
def server_files(built: tuple[Path, Path]) -> Iterator[dict[str, bytes]]:
    yield _assets(built[0], GREEDY)


def _leftovers(cache: Path) -> list[str]:
    root = cache / "datasets"
    return (
        sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
        if root.exists()
        else []
    )


def test_download__fetches_and_verifies_equal_to_the_build(
    built: tuple[Path, Path], server_files: dict[str, bytes], tmp_path: Path
) -> None:
    with _Server(server_files) as srv:
        folder = D.download(GREEDY, srv.url, tmp_path, built[1], backoff=0)
    assert D.verify(GREEDY, tmp_path, built[1]).ok
    a, b = _meta(built[0], GREEDY), json.loads((folder / "metadata.json").read_text())
    assert a["files"] == b["files"]
    assert D.load(GREEDY, tmp_path).steps.equals(D.load(GREEDY, built[0]).steps)


def test_download__base_url_from_env(
    built: tuple[Path, Path],
    server_files: dict[str, bytes],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    with _Server(server_files) as srv:
        monkeypatch.setenv(D.URL_ENV, srv.url)
        D.download(GREEDY, None, tmp_path, built[1], backoff=0)
        assert {r[0] for r in srv.requests} == set(server_files)


def test_download__resumes_a_dropped_transfer(
    built: tuple[Path, Path], server_files: dict[str, bytes], tmp_path: Path
) -> None:
    steps = D.parse_id(GREEDY).asset_name(STEPS0)
    assert steps == "recallgrid-maze-greedy-v0-steps-part-00000.parquet"
    with _Server(server_files, drop={steps: 1}) as srv:
        D.download(GREEDY, srv.url, tmp_path, built[1], backoff=0)
    ranges = [r for name, r in srv.requests if name == steps]
    assert ranges[0] is None and ranges[1] is not None and ranges[1].startswith("bytes=")
    assert int(ranges[1].split("=")[1].rstrip("-")) > 0
    assert D.verify(GREEDY, tmp_path, built[1]).ok


def test_download__gives_up_on_a_connection_that_always_drops(
    built: tuple[Path, Path], server_files: dict[str, bytes], tmp_path: Path
) -> None:
    steps = D.parse_id(GREEDY).asset_name(STEPS0)
    with _Server(server_files, drop={steps: 100}) as srv, pytest.raises(D.DatasetError) as e:
        D.download(GREEDY, srv.url, tmp_path, built[1], retries=2, backoff=0)
    assert STEPS0 in str(e.value) and "download failed" in str(e.value)
    assert _leftovers(tmp_path) == []


def test_download__refuses_a_corrupt_file_and_leaves_nothing(
    built: tuple[Path, Path], server_files: dict[str, bytes], tmp_path: Path
) -> None:
    name = D.parse_id(GREEDY).asset_name("episodes/part-00000.parquet")
    bad = dict(server_files)
    body = bytearray(bad[name])
    body[len(body) // 2] ^= 0xFF
    bad[name] = bytes(body)
    with _Server(bad) as srv, pytest.raises(D.DatasetError) as e:
        D.download(GREEDY, srv.url, tmp_path, built[1], backoff=0)
    assert "episodes/part-00000.parquet" in str(e.value) and "SHA-256 does not match" in str(
        e.value
    )
    assert _leftovers(tmp_path) == []


def test_download__missing_asset_is_a_clear_error(built: tuple[Path, Path], tmp_path: Path) -> None:
    with _Server({}) as srv, pytest.raises(D.DatasetError, match=r"part-00000\.parquet.*404"):
        D.download(GREEDY, srv.url, tmp_path, built[1], backoff=0)
    assert _leftovers(tmp_path) == []


class _StaticServer:
    """Serves a folder with the standard library's static file handler on 127.0.0.1."""

    def __init__(self, folder: Path) -> None:
        import functools

        class Quiet(http.server.SimpleHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

        handler = functools.partial(Quiet, directory=str(folder))
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> _StaticServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def test_download__without_a_mirror_says_how_to_name_one(
    built: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(D.DatasetError, match=rf"--from URL.*\${D.URL_ENV}"):
        D.download(GREEDY, None, tmp_path, built[1])
    assert datasets_main(["--cache", str(tmp_path), "download", GREEDY]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--from" in err and D.URL_ENV in err
    assert _leftovers(tmp_path) == []


def test_publish__a_static_server_of_the_folder_is_a_mirror(
    built: tuple[Path, Path], tmp_path: Path
) -> None:
    mirror = tmp_path / "mirror"
    for did in (GREEDY, OPTIMAL):
        assert D.publish(did, mirror, built[0], built[1]) == mirror
    manifest = json.loads((mirror / D.MANIFEST).read_text())
    assets = {
        D.parse_id(d).asset_name(f) for d in (GREEDY, OPTIMAL) for f in _meta(built[0], d)["files"]
    }
    assert set(manifest["assets"]) == assets and set(p.name for p in mirror.iterdir()) == {
        *assets,
        D.MANIFEST,
    }
    for asset, entry in manifest["assets"].items():
        assert entry["bytes"] == (mirror / asset).stat().st_size
        assert entry["sha256"] == D.file_sha256(mirror / asset)
    cache = tmp_path / "fresh"
    with _StaticServer(mirror) as srv:
        for did in (GREEDY, OPTIMAL):
            D.download(did, srv.url, cache, built[1], backoff=0)
    for did in (GREEDY, OPTIMAL):
        assert D.verify(did, cache, built[1]).ok
        assert D.load(did, cache).steps.equals(D.load(did, built[0]).steps)


def test_download__from_a_file_uri_mirror(built: tuple[Path, Path], tmp_path: Path) -> None:
    """A mirror published to a folder is also a mirror as a ``file://`` URI, checked the same
    way: a file that differs from metadata.json is refused and leaves nothing behind."""
    mirror = tmp_path / "mirror dir"  # a space: the URI quotes it
    D.publish(GREEDY, mirror, *built)
    D.download(GREEDY, mirror.as_uri(), tmp_path / "cache", built[1])
    assert D.verify(GREEDY, tmp_path / "cache", built[1]).ok
    part = next(mirror.glob("*-steps-part-00000.parquet"))
    part.write_bytes(part.read_bytes()[:-1] + b"x")
    with pytest.raises(D.DatasetError, match="SHA-256 does not match"):
        D.download(GREEDY, mirror.as_uri(), tmp_path / "c2", built[1])
    assert _leftovers(tmp_path / "c2") == []


def test_download__from_a_hugging_face_hub_dataset_repo(
    built: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``hf://datasets/ORG/NAME@REV`` fetches the mirror's assets by their Hub ``resolve``
    URLs, here from a Hub stand-in on 127.0.0.1 (``$HF_ENDPOINT``, as huggingface_hub reads it)
    serving a published mirror at ``datasets/ORG/NAME/resolve/REV/``."""
    pytest.importorskip("huggingface_hub")
    hub = tmp_path / "hub"
    D.publish(GREEDY, hub / "datasets" / "lab" / "recallgrid" / "resolve" / "v1", *built)
    cache = tmp_path / "cache"
    with _StaticServer(hub) as srv:
        monkeypatch.setenv("HF_ENDPOINT", srv.url)
        D.download(GREEDY, "hf://datasets/lab/recallgrid@v1", cache, built[1], backoff=0)
        with pytest.raises(D.DatasetError, match="404"):
            D.download(GREEDY, "hf://datasets/lab/recallgrid", tmp_path / "c2", built[1], 0, 0)
    assert D.verify(GREEDY, cache, built[1]).ok
    with pytest.raises(D.DatasetError, match="ORG/NAME"):
        D.download(GREEDY, "hf://datasets/recallgrid", tmp_path / "c3", built[1])


def test_download_all__fetches_what_is_there_and_names_the_missing(
    built: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mirror, cache = tmp_path / "mirror", tmp_path / "cache"
    D.publish(GREEDY, mirror, built[0], built[1])  # OPTIMAL and the other layouts are absent
    with _StaticServer(mirror) as srv:
        argv = ["--cache", str(cache), "download", "all", "--from", srv.url]
        assert datasets_main([*argv, "--cards", str(built[1]), "--retries", "0"]) == 1
    err = capsys.readouterr().err
    assert D.verify(GREEDY, cache, built[1]).ok
    missing = [d for d in D.DATASET_IDS if d != GREEDY]
    summary = " ".join(err.split())  # rich wraps long lines
    assert f"{len(missing)} of {len(D.DATASET_IDS)} datasets missing" in summary
    assert all(d in summary.rsplit("datasets missing", 1)[1] for d in missing)


def test_get__cache_else_mirror_else_a_checked_build(
    built: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    got = D.get(GREEDY, None, built[0], built[1])
    assert got.source == "cache" and got.path == D.dataset_dir(GREEDY, built[0])
    mirror = tmp_path / "mirror"
    D.publish(GREEDY, mirror, built[0], built[1])
    with _StaticServer(mirror) as srv:
        monkeypatch.setenv(D.URL_ENV, srv.url)
        got = D.get(GREEDY, None, tmp_path / "a", built[1])
    assert got.source == "mirror" and srv.url in got.message and "\n" not in got.message
    monkeypatch.delenv(D.URL_ENV)
    got = D.get(GREEDY, None, tmp_path / "b", built[1])
    assert got.source == "build" and "built locally" in got.message
    assert D.load(GREEDY, tmp_path / "b").steps.equals(D.load(GREEDY, built[0]).steps)
    # load(fetch=True) goes the same way: here a build checked against the committed card
    assert len(D.load(OPTIMAL, tmp_path / "c", fetch=True)) == D.DEFAULT_EPISODES


def test_get__a_build_that_differs_from_the_cards_is_refused(
    built: tuple[Path, Path], tmp_path: Path
) -> None:
    cards = tmp_path / "cards"
    folder = cards / D.parse_id(GREEDY).folder
    folder.mkdir(parents=True)
    meta = _meta(built[0], GREEDY)
    meta["files"][STEPS0]["content_sha256"] = "sha256:" + "0" * 64
    (folder / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(D.DatasetError, match=r"differs from the committed metadata.json"):
        D.get(GREEDY, None, tmp_path / "cache", cards)


def test_files__readable_by_others(built: tuple[Path, Path], tmp_path: Path) -> None:
    folder = D.dataset_dir(GREEDY, built[0])
    for f in folder.rglob("*"):
        assert f.stat().st_mode & 0o044 == 0o044, f
    mirror = tmp_path / "mirror"
    D.publish(GREEDY, mirror, built[0], built[1])
    with _StaticServer(mirror) as srv:
        got = D.download(GREEDY, srv.url, tmp_path / "dl", built[1], backoff=0)
    for f in [got, *got.rglob("*")]:
        assert f.stat().st_mode & 0o044 == 0o044, f


def test_publish__to_a_uri_through_pyarrow_fs(built: tuple[Path, Path], tmp_path: Path) -> None:
    mirror = tmp_path / "uri mirror"
    uri = mirror.as_uri()  # file:///.../uri%20mirror
    assert D.publish(GREEDY, uri, built[0], built[1]) == uri
    assert (mirror / D.MANIFEST).is_file()
    with _StaticServer(mirror) as srv:
        D.download(GREEDY, srv.url, tmp_path / "cache", built[1], backoff=0)
    assert D.verify(GREEDY, tmp_path / "cache", built[1]).ok
    with pytest.raises(D.DatasetError, match="cannot open it as a mirror"):
        D.publish(GREEDY, "nosuchscheme://bucket/x", built[0], built[1])


def test_publish__again_drops_the_assets_no_longer_in_the_dataset(
    built: tuple[Path, Path], tmp_path: Path
) -> None:
    mirror = tmp_path / "mirror"
    stale = "recallgrid-maze-greedy-v0-steps.parquet"  # the old single-file layout's asset
    (mirror).mkdir()
    (mirror / stale).write_bytes(b"old")
    other = {"dataset_id": OPTIMAL, "file": "x", "bytes": 1, "sha256": "sha256:0"}
    old = {"dataset_id": GREEDY, "file": "steps.parquet", "bytes": 3, "sha256": "sha256:0"}
    manifest = {"format": "recallgrid-datasets-mirror", "version": 1}
    manifest["assets"] = {stale: old, "other": other}
    (mirror / D.MANIFEST).write_text(json.dumps(manifest))
    D.publish(GREEDY, mirror, built[0], built[1])
    assets = json.loads((mirror / D.MANIFEST).read_text())["assets"]
    assert stale not in assets and not (mirror / stale).exists() and assets["other"] == other
    assert {e["file"] for a, e in assets.items() if a != "other"} == set(
        _meta(built[0], GREEDY)["files"]
    )


# ------------------------------------------------------------------------------------------
# export and third-party readers


def test_export_minari__loads_with_normalised_scores(
    built: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    D.export_minari(OPTIMAL, built[0], progress=True)
    mds = minari.load_dataset(OPTIMAL)
    assert mds.total_episodes == EPISODES
    ours = D.load(OPTIMAL, built[0])
    ep = next(iter(mds.iterate_episodes([0])))
    stored = next(ours.iter_episodes([0]))
    np.testing.assert_array_equal(ep.actions, stored.actions)
    np.testing.assert_array_equal(ep.rewards, stored.rewards)
    for i, (ep, stored) in enumerate(
        zip(mds.iterate_episodes(), ours.iter_episodes(), strict=True)
    ):
        assert ep.id == i and len(ep.actions) == len(stored)
        np.testing.assert_array_equal(ep.actions, stored.actions)
        np.testing.assert_array_equal(ep.rewards, stored.rewards)
        np.testing.assert_array_equal(ep.terminations, stored.terminations)
        np.testing.assert_array_equal(ep.truncations, stored.truncations)
        for k, v in stored.observations.items():
            np.testing.assert_array_equal(ep.observations[k][:-1], v)
            np.testing.assert_array_equal(ep.observations[k][-1], stored.final_observation[k])
        np.testing.assert_array_equal(ep.infos["subgoal"][:-1, 0], stored.subgoals)
        np.testing.assert_array_equal(ep.infos["picked"][1:, 0], stored.picked)
        np.testing.assert_array_equal(ep.infos["inventory"][1:, 0], stored.inventory)
    returns = ours.episodes.column("return").to_numpy()
    assert np.mean(minari.get_normalized_score(mds, returns)) == pytest.approx(1.0)
    rand = np.array([ours.metadata["ref_min_score"]])
    assert minari.get_normalized_score(mds, rand)[0] == pytest.approx(0.0)
    with pytest.raises(D.DatasetError, match="--force"):
        D.export_minari(OPTIMAL, built[0])


def test_export_mcap__same_episodes_on_json_channels(
    built: tuple[Path, Path], tmp_path: Path
) -> None:
    from mcap.reader import make_reader

    out = D.export_mcap(GREEDY, tmp_path / "greedy.mcap", built[0])
    ds = D.load(GREEDY, built[0])
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
            "/episode": "json",
            "/step": "json",
        }
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        steps = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/step"])]
    assert len(steps) == ds.steps.num_rows
    assert [s["action"] for s in steps] == ds.steps.column("action").to_pylist()
    assert [s["reward"] for s in steps] == ds.steps.column("reward").to_pylist()
    first = next(ds.iter_episodes([0]))
    assert steps[0]["observation"]["walls"] == first.observations["walls"][0].tolist()


def test_pyarrow_pandas_duckdb_read_a_table_from_its_folder(parted: Path) -> None:
    """Each table's folder of parts is a whole table to any Parquet reader, in episode order."""
    import pyarrow.dataset as pads

    duckdb = pytest.importorskip("duckdb")
    pd = pytest.importorskip("pandas")
    folder = D.dataset_dir(GREEDY, parted)
    ds = D.load(GREEDY, parted)
    assert len(list((folder / "steps").iterdir())) == 3  # three parts of 7, 7 and 6 episodes
    for table, ours in (("steps", ds.steps), ("episodes", ds.episodes)):
        assert pads.dataset(folder / table).to_table().equals(ours)
        assert pq.read_table(folder / table).equals(ours)
        frame = pd.read_parquet(folder / table)
        assert list(frame["episode_id"]) == ours.column("episode_id").to_pylist()
        if table == "steps":
            assert list(frame["step"]) == ours.column("step").to_pylist()
            assert list(frame["reward"]) == ours.column("reward").to_pylist()
    steps = (folder / "steps").as_posix() + "/*.parquet"
    episodes = (folder / "episodes").as_posix() + "/*.parquet"
    con = duckdb.connect()
    rows = con.execute(f"SELECT episode_id, step, action, reward FROM read_parquet('{steps}')")
    assert rows.fetchall() == list(
        zip(
            *(ds.steps.column(c).to_pylist() for c in ("episode_id", "step", "action", "reward")),
            strict=True,
        )
    )
    n, total = con.execute(
        f"SELECT count(DISTINCT episode_id), sum(reward) FROM read_parquet('{steps}')"
    ).fetchone()
    assert n == EPISODES
    assert total == pytest.approx(sum(ds.episodes.column("return").to_pylist()))
    (pos,) = con.execute(
        f"SELECT observation.position FROM read_parquet('{steps}') WHERE step = 0 LIMIT 1"
    ).fetchone()
    assert list(pos) == ds.steps.column("observation")[0]["position"].as_py()
    # The card's join gives every observation field of a step (episode 9 is in the second part).
    walls, position = con.execute(
        f"SELECT e.constant_observation.walls, s.observation.position FROM read_parquet('{steps}')"
        f" s JOIN read_parquet('{episodes}') e USING (episode_id) "
        "WHERE s.episode_id = 9 AND s.step = 2"
    ).fetchone()
    ep = next(ds.iter_episodes([9]))
    assert [list(row) for row in walls] == ep.observations["walls"][2].tolist()
    assert list(position) == ep.observations["position"][2].tolist()
    eps = pd.read_parquet(folder / "episodes")
    assert list(eps["seed"]) == list(range(EPISODES))


def test_bc_dataset__flattens_like_gymnasium(built: tuple[Path, Path]) -> None:
    pytest.importorskip("torch")
    from baselines.bc_dataset import BCDataset

    ds = D.load(GREEDY, built[0])
    bc = BCDataset(ds)
    assert len(bc) == ds.steps.num_rows
    obs, action, subgoal = bc[3]
    ep = next(ds.iter_episodes([0]))
    expected = gym.spaces.flatten(
        ds.observation_space, {k: v[3] for k, v in ep.observations.items()}
    )
    np.testing.assert_array_equal(obs.numpy(), expected.astype(np.float32))
    assert int(action) == ep.actions[3] and int(subgoal) == ep.subgoals[3]


# ------------------------------------------------------------------------------------------
# cards and CLI


def test_cards__generated_from_metadata(built: tuple[Path, Path]) -> None:
    card = (built[1] / "maze" / "greedy-v0" / "README.md").read_text()
    meta = json.loads((built[1] / "maze" / "greedy-v0" / "metadata.json").read_text())
    assert card == D.render_card(meta)
    assert "success rate" in card and "`steps/`" in card and "RecallGrid/Maze-v0" in card
    assert "read_parquet('steps/*.parquet')" in card
    for key in ("dataset_id", "versions", "observation_space", "action_space", "env_spec", "seeds"):
        assert key in meta
    assert set(meta["versions"]) == {"recallgrid", "pyarrow", "numpy"}
    assert "recallgrid/maze/greedy-v0" in (built[1] / "README.md").read_text()


def test_committed_cards__one_per_dataset_and_current() -> None:
    for did in D.DATASET_IDS:
        folder = D.CARDS_DIR / D.parse_id(did).folder
        meta = json.loads((folder / "metadata.json").read_text())
        assert meta["dataset_id"] == did and meta["total_episodes"] == D.DEFAULT_EPISODES
        assert (folder / "README.md").read_text() == D.render_card(meta)
    assert (D.CARDS_DIR / "README.md").read_text() == D.render_index(D.CARDS_DIR)


def test_cli__list_build_verify_export(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = str(tmp_path / "cache")
    assert (
        datasets_main(["--cache", cache, "build", GREEDY, "--episodes", "5", "--workers", "1"]) == 0
    )
    assert datasets_main(["--cache", cache, "list"]) == 0
    assert "cached" in capsys.readouterr().out
    assert datasets_main(["--cache", cache, "verify", GREEDY]) == 0
    out = tmp_path / "x.mcap"
    assert (
        datasets_main(
            ["--cache", cache, "export", GREEDY, "--format", "mcap", "--output", str(out)]
        )
        == 0
    )
    assert out.stat().st_size > 0
    capsys.readouterr()
    assert datasets_main(["--cache", cache, "verify", OPTIMAL]) == 1
    assert "metadata.json missing" in capsys.readouterr().err
    assert datasets_main(["--cache", cache, "build", "recallgrid/nope/greedy-v0"]) == 2
    assert "unknown dataset" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        datasets_main(["export", GREEDY, "--format", "csv"])
