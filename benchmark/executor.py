"""One small interface for parallel work: scoring episodes, building datasets, training sweeps.

Callers hand an executor a picklable function and a list of items and get the results back in
order. ``LocalExecutor`` uses local processes; a Ray (or other cluster) backend only has to
implement ``map`` to slot in behind ``get_executor`` without touching any caller.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol, TypeVar

from rich.progress import Progress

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


def _progress(results: Iterable[R], total: int, desc: str | None) -> Iterator[R]:
    if desc is None:
        yield from results
        return
    with Progress(transient=False, disable=total == 0) as bar:
        task = bar.add_task(desc, total=total)
        for r in results:
            bar.advance(task)
            yield r


class SerialExecutor:
    """Runs everything in this process (workers = 1)."""

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str | None = None) -> Iterator[R]:
        return _progress(map(fn, items), len(items), desc)

    def close(self) -> None:
        pass


class LocalExecutor:
    """Runs items on a pool of local processes (spawned, so nothing leaks from the parent).

    The pool starts with the first ``map`` and serves every later one until ``close()``.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str | None = None) -> Iterator[R]:
        if self._pool is None:
            ctx = mp.get_context("spawn")
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        return _progress(self._pool.map(fn, items), len(items), desc)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


def get_executor(workers: int | None = None) -> Executor:
    """An executor for ``workers`` processes (None: one per CPU; 1: this process)."""
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"workers must be at least 1, got {n}")
    return SerialExecutor() if n == 1 else LocalExecutor(n)
