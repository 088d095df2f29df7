"""Exports of a dataset: to Minari, and to an MCAP file for Foxglove and Rerun."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import SUBGOAL_NONE
from benchmark.datasets.cards import render_card
from benchmark.datasets.loader import load
from benchmark.datasets.progress import Progress
from benchmark.datasets.spec import DatasetError, versions
from benchmark.datasets.store import atomic_write

MINARI_CHUNK_EPISODES = 500  # episodes per bulk write: one open file per episode folder


def export_minari(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    force: bool = False,
    progress: bool = False,
) -> Any:
    """The dataset as a Minari dataset of the same id (in ``$MINARI_DATASETS_PATH``), in its
    arrow format.

    Minari is asked to create the dataset (its metadata, spaces and env spec) without
    episodes; the episodes are then encoded with Minari's own arrow encoders for the whole
    dataset at once and written in its layout (a folder per episode, zstd-compressed) in a few
    bulk writes. Minari's ``update_episodes`` measures the folder's size after each episode,
    which made 1,000 episodes take minutes.
    """
    import minari
    import pyarrow as pa
    import pyarrow.dataset as pads
    from minari.dataset._storages.arrow_storage import _encode_info, _encode_space

    ds = load(dataset_id, cache_dir)
    if ds.id in minari.list_local_datasets():
        if not force:
            raise DatasetError(
                f"Minari already has a local dataset {ds.id!r}: pass --force to replace it"
            )
        minari.delete_dataset(ds.id)
    env_id = ds.metadata["env_spec"]["id"]
    mds = minari.create_dataset_from_buffers(
        dataset_id=ds.id,
        buffer=[],
        env=env_id,
        eval_env=env_id,
        algorithm_name=f"{ds.metadata['expert']} expert",
        code_permalink="https://github.com/recallgrid/recallgrid",
        author="RecallGrid",
        author_email="recallgrid@users.noreply.github.com",
        ref_min_score=ds.metadata["ref_min_score"],
        ref_max_score=ds.metadata["ref_max_score"],
        description=render_card(ds.metadata),
        data_format="arrow",
    )
    storage = mds.storage
    data_path = Path(storage.data_path)
    cols = ds.step_arrays()
    final = ds.final_observations()
    lengths = ds.episodes.column("length").to_numpy()
    seeds = ds.episodes.column("seed").to_numpy()
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    n_eps = len(ds)
    write_options = pads.IpcFileFormat().make_write_options(compression="zstd")
    with Progress(f"exporting {ds.id} to Minari", n_eps, progress) as bar:
        for first in range(0, n_eps, MINARI_CHUNK_EPISODES):
            last = min(first + MINARI_CHUNK_EPISODES, n_eps)
            lo, hi = int(offsets[first]), int(offsets[last])
            lens = lengths[first:last]
            # Minari stores L + 1 rows an episode: the observations and the reset's info, then
            # the final observation; actions, rewards and flags get a zero row at the end.
            rows = np.arange(hi - lo) + np.repeat(np.arange(last - first), lens)
            ends = np.cumsum(lens + 1) - 1
            size = hi - lo + (last - first)

            padded = functools.partial(_rows_and_ends, rows=rows, ends=ends, size=size)

            obs = {
                k: padded(v[lo:hi], final[k][first:last]) for k, v in cols["observation"].items()
            }
            starts = ends - lens  # the reset's row of each episode
            info_rows = np.arange(size)
            after = np.setdiff1d(info_rows, starts)  # rows after a step: that step's info
            subgoal = np.full(size, SUBGOAL_NONE, cols["subgoal"].dtype)
            subgoal[rows] = cols["subgoal"][lo:hi]
            picked = np.full(size, -1, cols["picked"].dtype)
            picked[after] = cols["picked"][lo:hi]
            inventory = np.zeros(size, cols["inventory"].dtype)
            inventory[after] = cols["inventory"][lo:hi]
            batch = {
                "episode_id": np.repeat(np.arange(first, last, dtype=np.int32), lens + 1),
                "observations": _encode_space(ds.observation_space, obs, jpeg_encoding=False),
                "actions": _encode_space(
                    ds.action_space, padded(cols["action"][lo:hi], 0), jpeg_encoding=False
                ),
                "rewards": padded(cols["reward"][lo:hi], 0),
                "terminations": padded(cols["terminated"][lo:hi], False),
                "truncations": padded(cols["truncated"][lo:hi], False),
                # (L + 1, 1): Minari's arrow storage cannot decode scalar info entries.
                "infos": _encode_info(
                    {
                        "subgoal": subgoal[:, None],
                        "picked": picked[:, None],
                        "inventory": inventory[:, None],
                    }
                ),
            }
            pads.write_dataset(
                pa.table(batch),
                data_path,
                format="arrow",
                file_options=write_options,
                partitioning=["episode_id"],
                existing_data_behavior="overwrite_or_ignore",
                max_partitions=last - first + 1,
                max_open_files=last - first + 1,
                preserve_order=True,
            )
            for i in range(first, last):
                meta = {"id": i, "total_steps": int(lengths[i]), "seed": int(seeds[i])}
                (data_path / str(i) / "metadata.json").write_text(json.dumps(meta))
            bar.advance(last - first)
    storage.update_metadata(
        {
            "total_steps": int(offsets[-1]),
            "total_episodes": n_eps,
            "dataset_size": storage.get_size(),
        }
    )
    return minari.load_dataset(ds.id)


def _rows_and_ends(
    step_values: np.ndarray, end_values: Any, rows: np.ndarray, ends: np.ndarray, size: int
) -> np.ndarray:
    """``size`` rows: the steps' values at ``rows``, ``end_values`` at ``ends``, else zero."""
    out = np.zeros((size, *step_values.shape[1:]), step_values.dtype)
    out[rows] = step_values
    out[ends] = end_values
    return out


MCAP_EPISODE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "recallgrid.Episode",
    "properties": {
        "episode_id": {"type": "integer"},
        "seed": {"type": "integer"},
        "length": {"type": "integer"},
        "return": {"type": "number"},
        "success": {"type": "boolean"},
        "optimal_length": {"type": "integer"},
        "final_observation": {"type": "object"},
    },
}
MCAP_STEP_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "recallgrid.Step",
    "properties": {
        "episode_id": {"type": "integer"},
        "step": {"type": "integer"},
        "observation": {"type": "object", "description": "observation_space keys -> nested lists"},
        "action": {"type": "integer"},
        "reward": {"type": "number"},
        "terminated": {"type": "boolean"},
        "truncated": {"type": "boolean"},
        "subgoal": {"type": "integer"},
        "picked": {"type": "integer"},
        "inventory": {"type": "number"},
    },
}
MCAP_STEP_NS = 100_000_000  # log time between steps: 10 steps a second on a viewer's timeline


def export_mcap(
    dataset_id: str,
    output: str | os.PathLike[str],
    cache_dir: str | os.PathLike[str] | None = None,
    force: bool = False,
    progress: bool = False,
) -> Path:
    """The dataset as one .mcap file: JSON messages on ``/episode`` (one an episode, at its
    start) and ``/step`` (one a step), on a synthetic clock; the metadata as an MCAP metadata
    record ``recallgrid.dataset``. An existing ``output`` is replaced only with ``force``."""
    from mcap.writer import Writer

    out = Path(output)
    if out.exists() and not force:
        raise DatasetError(
            f"{out}: exists; pass --force to overwrite it, or choose another --output"
        )
    ds = load(dataset_id, cache_dir)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f, Progress(f"exporting {ds.id} to MCAP", len(ds), progress) as bar:
            w = Writer(f)
            w.start(profile="", library=f"recallgrid {versions()['recallgrid']}")
            chans = {}
            for topic, schema in (("/episode", MCAP_EPISODE_SCHEMA), ("/step", MCAP_STEP_SCHEMA)):
                sid = w.register_schema(
                    name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
                )
                chans[topic] = w.register_channel(
                    topic=topic, message_encoding="json", schema_id=sid
                )
            w.add_metadata("recallgrid.dataset", {"metadata.json": json.dumps(ds.metadata)})
            t, seq = 0, 0
            ep_rows = ds.episodes.drop_columns(
                ["constant_observation", "final_observation"]
            ).to_pylist()
            for ep, row in zip(ds.iter_episodes(), ep_rows, strict=True):
                msg = dict(row)
                msg["final_observation"] = {k: v.tolist() for k, v in ep.final_observation.items()}
                w.add_message(chans["/episode"], t, json.dumps(msg).encode(), t, seq)
                seq += 1
                for k in range(len(ep)):
                    step = {
                        "episode_id": ep.episode_id,
                        "step": k,
                        "observation": {key: v[k].tolist() for key, v in ep.observations.items()},
                        "action": int(ep.actions[k]),
                        "reward": float(ep.rewards[k]),
                        "terminated": bool(ep.terminations[k]),
                        "truncated": bool(ep.truncations[k]),
                        "subgoal": int(ep.subgoals[k]),
                        "picked": int(ep.picked[k]),
                        "inventory": float(ep.inventory[k]),
                    }
                    w.add_message(chans["/step"], t, json.dumps(step).encode(), t, seq)
                    seq += 1
                    t += MCAP_STEP_NS
                bar.advance()
            w.finish()

    atomic_write(out, write)
    return out
