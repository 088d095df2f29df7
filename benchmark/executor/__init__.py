"""One small interface for parallel work: scoring episodes, building datasets, training sweeps.

Callers hand an executor a picklable function and a list of items and get the results back in
order. ``LocalExecutor`` uses local processes, ``RayExecutor`` (:mod:`.ray_backend`, imported
only when asked for) Ray tasks on this machine or a cluster; another backend only has to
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


BACKENDS = ("local", "ray")
ENV_VAR = "RECALLGRID_EXECUTOR"  # the backend when none is named


def get_executor(workers: int | None = None, backend: str | None = None) -> Executor:
    """An executor for ``workers`` processes (None: one per CPU; 1: this process, locally).

    ``backend`` is ``local`` (processes of this machine) or ``ray`` (Ray tasks: at
    ``$RAY_ADDRESS`` if set, else on a Ray started here with ``workers`` CPUs and kept for this
    process's later executors); None reads ``$RECALLGRID_EXECUTOR``, and without it, ``local``.
    """
    name = backend if backend is not None else (os.environ.get(ENV_VAR) or "local")
    if name not in BACKENDS:
        where = f" (from ${ENV_VAR})" if backend is None else ""
        raise ValueError(f"unknown executor {name!r}{where}: expected one of {', '.join(BACKENDS)}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if name == "ray":
        from benchmark.executor.ray_backend import RayExecutor

        return RayExecutor(workers)
    n = workers if workers is not None else (os.cpu_count() or 1)
    return SerialExecutor() if n == 1 else LocalExecutor(n)


__all__ = ["BACKENDS", "Executor", "LocalExecutor", "SerialExecutor", "get_executor"]
