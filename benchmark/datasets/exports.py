"""Exports of a dataset: to Minari, and to an MCAP file for Foxglove and Rerun."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.constants import SUBGOAL_NONE
from benchmark.datasets.cards import render_card
from benchmark.datasets.loader import load
from benchmark.datasets.spec import DatasetError, versions
from benchmark.datasets.store import atomic_write


def export_minari(
    dataset_id: str,
    cache_dir: str | os.PathLike[str] | None = None,
    force: bool = False,
) -> Any:
    """The dataset as a Minari dataset of the same id (in ``$MINARI_DATASETS_PATH``)."""
    import minari
    from minari.data_collector import EpisodeBuffer

    ds = load(dataset_id, cache_dir)
    if ds.id in minari.list_local_datasets():
        if not force:
            raise DatasetError(
                f"Minari already has a local dataset {ds.id!r}: pass --force to replace it"
            )
        minari.delete_dataset(ds.id)
    buffers = []
    for ep in ds.iter_episodes():
        obs = {
            k: np.concatenate([v, ep.final_observation[k][None]])
            for k, v in ep.observations.items()
        }
        buffers.append(
            EpisodeBuffer(
                id=ep.episode_id,
                seed=ep.seed,
                observations=obs,
                actions=ep.actions,
                rewards=list(ep.rewards),
                terminations=list(ep.terminations),
                truncations=list(ep.truncations),
                # Minari's infos start with the reset's: L + 1 entries, like observations;
                # (L + 1, 1) because its arrow storage cannot decode scalar entries.
                infos={
                    "subgoal": np.concatenate([ep.subgoals, [SUBGOAL_NONE]])[:, None],
                    "picked": np.concatenate([[-1], ep.picked])[:, None],
                    "inventory": np.concatenate([[0.0], ep.inventory])[:, None],
                },
            )
        )
    return minari.create_dataset_from_buffers(
        dataset_id=ds.id,
        buffer=buffers,
        env=ds.metadata["env_spec"]["id"],
        eval_env=ds.metadata["env_spec"]["id"],
        algorithm_name=f"{ds.metadata['expert']} expert",
        code_permalink="https://github.com/recallgrid/recallgrid",
        author="RecallGrid",
        author_email="recallgrid@users.noreply.github.com",
        ref_min_score=ds.metadata["ref_min_score"],
        ref_max_score=ds.metadata["ref_max_score"],
        description=render_card(ds.metadata),
        data_format="arrow",
    )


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
        with open(tmp, "wb") as f:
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
            w.finish()

    atomic_write(out, write)
    return out
