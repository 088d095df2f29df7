"""Local backends of the executor: this process (one worker), or a pool of spawned processes."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

from rich.progress import Progress

T = TypeVar("T")
R = TypeVar("R")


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
