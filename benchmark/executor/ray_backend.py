"""The Ray backend of the executor: one Ray task per item, on a local Ray or a cluster.

It connects to the cluster at ``$RAY_ADDRESS`` when that is set, and otherwise starts a Ray of
its own on this machine (shut down again by ``close()``). Ray is imported only here, when this
backend is asked for (``pip install recallgrid[ray]``).

Each task runs ``fn(item)`` in a Ray worker process, which keeps what it loads from one task to
the next, as a local worker does. A task whose worker dies (killed, out of memory, its node
lost) is retried up to three times; an exception raised by ``fn`` itself is not retried, so no
item is ever played twice for one result. An item still lost after its retries raises
``BrokenProcessPool``, as a local pool does when a worker dies, so that callers handle both
alike.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from benchmark.executor.local import _progress

T = TypeVar("T")
R = TypeVar("R")

MAX_RETRIES = 3  # attempts after the first, for a task whose worker died


def _ray() -> Any:
    try:
        import ray
    except ImportError as e:  # the optional extra is not installed
        raise ImportError(
            "the ray executor needs Ray: pip install 'recallgrid[ray]' (on every node)"
        ) from e
    return ray


class RayExecutor:
    """Runs items as Ray tasks; yields the results in the order of the items.

    ``workers`` is the number of CPUs of a Ray started here (None: one per CPU); on a cluster
    (``$RAY_ADDRESS``, or a Ray this process is already connected to) the cluster's CPUs decide.
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers
        self._started = False  # whether close() should shut down the Ray this started
        self._task: Any = None  # _call as a Ray remote function, once connected

    def _connect(self) -> Any:
        ray = _ray()
        if not ray.is_initialized():
            if os.environ.get("RAY_ADDRESS"):
                ray.init(address=os.environ["RAY_ADDRESS"])
            else:
                ray.init(
                    address="local",
                    num_cpus=self.workers or os.cpu_count() or 1,
                    include_dashboard=False,
                )
                self._started = True
        return ray

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str | None = None) -> Iterator[R]:
        ray = self._connect()
        if self._task is None:
            self._task = ray.remote(max_retries=MAX_RETRIES, retry_exceptions=False)(_call)
        shared = ray.put(fn)  # sent once, not with every item
        refs = [self._task.remote(shared, item) for item in items]
        return _progress(_gathered(ray, refs), len(refs), desc)

    def close(self) -> None:
        self._task = None
        if self._started:
            _ray().shutdown()
            self._started = False


def _call(fn: Callable[[T], R], item: T) -> R:
    """One task: ``fn(item)`` in a Ray worker (any callable, builtins included)."""
    return fn(item)


def _gathered(ray: Any, refs: list[Any]) -> Iterator[Any]:
    """Each task's result in the order of ``refs``. When the caller stops early (an error, the
    generator closed), the tasks not yet fetched are cancelled: force-cancelled, so that a worker
    interrupted mid-item is ended rather than kept with half-done state."""
    lost = (
        ray.exceptions.WorkerCrashedError,
        ray.exceptions.NodeDiedError,
        ray.exceptions.OutOfMemoryError,
    )
    fetched = 0
    try:
        for ref in refs:
            try:
                result = ray.get(ref)
            except lost as e:
                raise BrokenProcessPool(
                    f"a Ray worker died {1 + MAX_RETRIES} times on one item: {e}"
                ) from e
            fetched += 1
            yield result
    finally:
        for ref in refs[fetched:]:
            ray.cancel(ref, force=True)
