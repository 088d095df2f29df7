"""A torch ``Dataset`` for behavioural cloning over an expert dataset's step table.

Item ``i`` is step ``i`` of the table: ``(observation, action, subgoal)``, the observation
flattened as ``gymnasium.spaces.flatten`` would (the space's keys in order, each row-major), as
float32. The whole table is flattened once, up front: at 40,000 steps of about 350 values that is
a few tens of MB, and training then reads rows with no conversion.

    from baselines.bc_dataset import BCDataset
    data = BCDataset("recallgrid/maze/greedy-v0")
    loader = torch.utils.data.DataLoader(data, batch_size=256, shuffle=True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from benchmark import datasets


class BCDataset(TorchDataset):
    """(observation (D,) float32, action () int64, subgoal () int64) per step of a dataset."""

    def __init__(
        self,
        dataset: str | datasets.Dataset,
        cache_dir: str | None = None,
        keys: Sequence[str] | None = None,
    ) -> None:
        ds = dataset if isinstance(dataset, datasets.Dataset) else datasets.load(dataset, cache_dir)
        self.dataset_id = ds.id
        self.keys = tuple(keys) if keys is not None else tuple(ds.observation_space.spaces)
        cols = ds.step_arrays()
        obs = cols["observation"]
        n = ds.steps.num_rows
        self.observations = torch.from_numpy(
            np.concatenate([obs[k].reshape(n, -1).astype(np.float32) for k in self.keys], axis=1)
        )
        self.actions = torch.from_numpy(cols["action"].astype(np.int64))
        self.subgoals = torch.from_numpy(cols["subgoal"].astype(np.int64))
        self.episode_ids = torch.from_numpy(cols["episode_id"].astype(np.int64))

    @property
    def observation_dim(self) -> int:
        return int(self.observations.shape[1])

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.observations[i], self.actions[i], self.subgoals[i]
