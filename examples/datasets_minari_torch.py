"""An expert dataset from the cache, exported to Minari, and fed to a PyTorch ``DataLoader``.

Shows the three doors onto RecallGrid's demonstrations: ``benchmark.datasets.load`` (the native
tables, every observation key at every step; built locally first if the cache lacks it,
deterministically from the training seeds), ``benchmark.datasets.export_minari`` then
``minari.load_dataset`` (Minari's ``EpisodeData``, observations with the final one appended),
and ``baselines.bc_dataset.BCDataset`` (flattened ``(observation, action, subgoal)`` steps) in a
``torch.utils.data.DataLoader``. The cache is ``$RECALLGRID_CACHE`` (default: the user cache),
Minari's folder ``$MINARI_DATASETS_PATH`` (default: ``~/.minari/datasets``):

    python examples/datasets_minari_torch.py --dataset recallgrid/cross/greedy-v0 --episodes 1000
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the tour; returns what it saw (counts, shapes) for a caller to check."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="recallgrid/cross/greedy-v0", help="dataset id")
    parser.add_argument(
        "--episodes", type=int, default=1_000, help="episodes to build if the cache lacks it"
    )
    parser.add_argument("--show", type=int, default=3, help="Minari episodes to print")
    parser.add_argument("--batch-size", type=int, default=256, help="DataLoader batch size")
    args = parser.parse_args(argv)

    import minari
    import torch
    from torch.utils.data import DataLoader

    from baselines.bc_dataset import BCDataset
    from benchmark import datasets

    # 1. The native dataset (built into the cache if missing).
    try:
        ds = datasets.load(args.dataset)
    except datasets.DatasetError:
        print(f"building {args.dataset} ({args.episodes} episodes) into {datasets.cache_root()}")
        datasets.build(args.dataset, episodes=args.episodes, progress=True)
        ds = datasets.load(args.dataset)
    scores = ds.metadata["scores"]
    print(f"{ds.id}: {len(ds)} episodes, {ds.steps.num_rows} steps, at {ds.path}")
    print(f"  success rate {scores['success_rate']}, mean return {scores['mean_return']}")

    # 2. Minari: export (replacing an older export of the same id), open, iterate.
    datasets.export_minari(ds.id, force=True)
    mds = minari.load_dataset(ds.id)
    print(f"minari {mds.spec.dataset_id}: {mds.total_episodes} episodes, {mds.total_steps} steps")
    lengths = []
    for ep in mds.iterate_episodes(range(min(args.show, mds.total_episodes))):
        lengths.append(len(ep.actions))
        print(
            f"  episode {ep.id}: {len(ep.actions)} steps, return {np.sum(ep.rewards):.1f}, "
            f"terminated {bool(ep.terminations[-1])}, position "
            f"{ep.observations['position'].shape} (steps + 1, 2)"
        )

    # 3. PyTorch: flattened steps in a shuffled DataLoader.
    data = BCDataset(ds)
    loader = DataLoader(data, batch_size=args.batch_size, shuffle=True)
    obs, action, subgoal = next(iter(loader))
    print(
        f"torch: {len(data)} steps of {data.observation_dim} features; a batch: observations "
        f"{tuple(obs.shape)} {obs.dtype}, actions {tuple(action.shape)}, subgoals "
        f"{tuple(subgoal.shape)}"
    )
    counts = torch.bincount(data.actions, minlength=int(ds.action_space.n))
    print(f"  action counts (0-3 move, 4 recall): {counts.tolist()}")
    return {
        "episodes": len(ds),
        "steps": ds.steps.num_rows,
        "minari_episodes": mds.total_episodes,
        "minari_steps": mds.total_steps,
        "minari_lengths": lengths,
        "observation_dim": data.observation_dim,
        "batch_shapes": (tuple(obs.shape), tuple(action.shape), tuple(subgoal.shape)),
        "batches": len(loader),
    }


if __name__ == "__main__":
    main()
