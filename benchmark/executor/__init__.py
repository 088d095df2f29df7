"""One small interface for parallel work: scoring episodes, building datasets, training sweeps.

Callers hand an executor a picklable function and a list of items and get the results back in
order. ``LocalExecutor`` uses local processes; a Ray (or other cluster) backend only has to
implement ``map`` and ``close``, in a module of its own here, to slot in behind ``get_executor``
without touching any caller.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol, TypeVar

from benchmark.executor.local import LocalExecutor, SerialExecutor

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    """Runs ``fn`` over ``items``; yields the results in the order of ``items``.

    Workers may be kept from one ``map`` to the next (so that what they load once, they keep);
    ``close()`` releases them.
    """

    def map(
        self, fn: Callable[[T], R], items: Sequence[T], desc: str | None = None
    ) -> Iterator[R]: ...

    def close(self) -> None: ...


def get_executor(workers: int | None = None) -> Executor:
    """An executor for ``workers`` processes (None: one per CPU; 1: this process)."""
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"workers must be at least 1, got {n}")
    return SerialExecutor() if n == 1 else LocalExecutor(n)


__all__ = ["Executor", "LocalExecutor", "SerialExecutor", "get_executor"]
