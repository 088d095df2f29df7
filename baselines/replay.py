"""A ring replay buffer of named numpy columns, sampled into torch tensors."""

from __future__ import annotations

import numpy as np
import torch

Batch = dict[str, np.ndarray]


class Replay:
    """Fixed capacity; the oldest rows are overwritten first. Columns are fixed by the first add."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.size = 0
        self.head = 0
        self.cols: Batch = {}

    @classmethod
    def of(cls, batch: Batch) -> Replay:
        """A buffer holding exactly ``batch`` (the expert data)."""
        r = cls(max(len(next(iter(batch.values()))), 1))
        r.add(batch)
        return r

    def add(self, batch: Batch) -> None:
        n = len(next(iter(batch.values())))
        if n == 0:
            return
        if not self.cols:
            self.cols = {
                k: np.zeros((self.capacity, *v.shape[1:]), v.dtype) for k, v in batch.items()
            }
        idx = (self.head + np.arange(n)) % self.capacity
        for k, v in batch.items():
            self.cols[k][idx] = v
        self.head = int((self.head + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def __len__(self) -> int:
        return self.size

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        idx = rng.integers(self.size, size=n)
        return {k: torch.from_numpy(v[idx]) for k, v in self.cols.items()}

    def state_dict(self) -> dict[str, object]:
        return {
            "size": self.size,
            "head": self.head,
            "cols": {k: torch.from_numpy(v[: self.size].copy()) for k, v in self.cols.items()},
        }

    def load_state_dict(self, d: dict) -> None:
        self.size, self.head = int(d["size"]), int(d["head"])
        self.cols = {}
        for k, v in d["cols"].items():
            arr = v.numpy()
            self.cols[k] = np.zeros((self.capacity, *arr.shape[1:]), arr.dtype)
            self.cols[k][: len(arr)] = arr
