"""Expert demonstration datasets: ids and cache, build, store, load, verify, mirror, export.

One dataset per built-in layout and expert, ``recallgrid/<layout>/<expert>-v<N>``; episode ``i``
plays the map of training seed ``i``. A dataset is a folder of ``metadata.json``, its card and a
folder of Parquet parts per table, ``steps/part-NNNNN.parquet`` and ``episodes/part-NNNNN.parquet``
(see :mod:`benchmark.datasets.builder` for the columns):

- :mod:`~benchmark.datasets.spec`: ids, seeds, the cache and the committed cards' folder;
- :mod:`~benchmark.datasets.builder`: experts as batched policies played on the core, the tables,
  the metadata;
- :mod:`~benchmark.datasets.store`: Arrow types of the spaces, content checksums, atomic writes;
- :mod:`~benchmark.datasets.cards`: the generated README card of each dataset;
- :mod:`~benchmark.datasets.loader`: :class:`Dataset`, every observation key at every step;
- :mod:`~benchmark.datasets.verifier`: checksums and an exact replay on the core;
- :mod:`~benchmark.datasets.mirror`: get (cache, mirror or build), download over HTTP (resumed,
  checked), publish a mirror;
- :mod:`~benchmark.datasets.progress`: the progress bars;
- :mod:`~benchmark.datasets.exports`: Minari and MCAP.
"""

from __future__ import annotations

from benchmark.datasets.builder import EPISODE_KEYS, STEP_KEYS, PlanPolicy, build, plan_subgoals
from benchmark.datasets.cards import render_card, render_index, write_cards
from benchmark.datasets.exports import export_mcap, export_minari
from benchmark.datasets.loader import Dataset, Episode, load
from benchmark.datasets.mirror import Got, download, get, publish
from benchmark.datasets.spec import (
    CACHE_ENV,
    CARDS_DIR,
    DATASET_IDS,
    DEFAULT_EPISODES,
    EVAL_SEED_START,
    MANIFEST,
    STORAGE,
    TABLES,
    TRAIN_SEEDS,
    URL_ENV,
    DatasetError,
    DatasetSpec,
    cache_root,
    dataset_dir,
    parse_id,
    part_name,
    resolve_ids,
)
from benchmark.datasets.store import content_checksum, file_sha256
from benchmark.datasets.verifier import VerifyReport, verify

__all__ = [
    "CACHE_ENV",
    "CARDS_DIR",
    "DATASET_IDS",
    "DEFAULT_EPISODES",
    "EPISODE_KEYS",
    "EVAL_SEED_START",
    "MANIFEST",
    "STEP_KEYS",
    "STORAGE",
    "TABLES",
    "TRAIN_SEEDS",
    "URL_ENV",
    "Dataset",
    "DatasetError",
    "DatasetSpec",
    "Episode",
    "Got",
    "PlanPolicy",
    "VerifyReport",
    "build",
    "cache_root",
    "content_checksum",
    "dataset_dir",
    "download",
    "export_mcap",
    "export_minari",
    "file_sha256",
    "get",
    "load",
    "parse_id",
    "part_name",
    "plan_subgoals",
    "publish",
    "render_card",
    "render_index",
    "resolve_ids",
    "verify",
    "write_cards",
]
