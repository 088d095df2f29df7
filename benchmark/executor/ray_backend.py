"""The Ray backend of the executor: one Ray task per item, on a local Ray or a cluster.

It connects to the cluster at ``$RAY_ADDRESS`` when that is set, and otherwise starts a Ray of
its own on this machine, kept for every later executor of this process that asks for as many
CPUs (starting one costs seconds) and shut down when the process exits. Ray is imported only
here, when this backend is asked for (``pip install recallgrid[ray]``).

Each task runs ``fn(item)`` in a Ray worker process, which keeps what it loads from one task to
the next, as a local worker does. A task whose worker dies (killed, out of memory, its node
lost) is retried up to three times; an exception raised by ``fn`` itself is not retried, so no
item is ever played twice for one result. An item still lost after its retries raises
``BrokenProcessPool``, as a local pool does when a worker dies, so that callers handle both
alike.
"""

from __future__ import annotations

import atexit
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from benchmark.executor.local import _progress

T = TypeVar("T")
R = TypeVar("R")

MAX_RETRIES = 3  # attempts after the first, for a task whose worker died
_STARTED: dict[str, Any] = {}  # the Ray this process started, while it runs: cpus, address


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
        self._task: Any = None  # _call as a Ray remote function, once connected

    def _connect(self) -> Any:
        ray = _ray()
        cpus = self.workers or os.cpu_count() or 1
        if not ray.is_initialized() or _STARTED.get("address") != _address(ray):
            _STARTED.clear()  # ours was shut down by someone else (who may have started theirs)
        elif _STARTED["cpus"] != cpus:
            _shutdown()  # this process's own Ray, of another size
        if not ray.is_initialized():
            if os.environ.get("RAY_ADDRESS"):
                ray.init(address=os.environ["RAY_ADDRESS"])
            else:
                ray.init(address="local", num_cpus=cpus, include_dashboard=False)
                _STARTED.update(cpus=cpus, address=_address(ray))
        return ray

    def map(self, fn: Callable[[T], R], items: Sequence[T], desc: str | None = None) -> Iterator[R]:
        ray = self._connect()
        if self._task is None:
            self._task = ray.remote(max_retries=MAX_RETRIES, retry_exceptions=False)(_call)
        shared = ray.put(fn)  # sent once, not with every item
        refs = [self._task.remote(shared, item) for item in items]
        return _progress(_gathered(ray, refs), len(refs), desc)

    def close(self) -> None:
        """Forget the remote function; a Ray this process started is kept until it exits."""
        self._task = None


def _address(ray: Any) -> str | None:
    return ray.get_runtime_context().gcs_address if ray.is_initialized() else None


def _shutdown() -> None:
    """Shut down the Ray this process started, if it still runs."""
    if _STARTED:
        ray = _ray()
        if _STARTED.pop("address") == _address(ray):
            ray.shutdown()
        _STARTED.clear()


atexit.register(_shutdown)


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
