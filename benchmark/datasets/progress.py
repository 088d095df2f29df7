"""A rich progress bar over a count of episodes or steps, or nothing when disabled."""

from __future__ import annotations

from typing import Any


class Progress:
    """``with Progress(desc, total, enabled) as bar: bar.advance(n)``; silent when disabled."""

    def __init__(self, desc: str, total: int, enabled: bool) -> None:
        self.desc, self.total, self.enabled = desc, total, enabled
        self._p: Any = None
        self._task: Any = None

    def __enter__(self) -> Progress:
        if self.enabled:
            import rich.progress as rp

            self._p = rp.Progress(
                *rp.Progress.get_default_columns(), rp.MofNCompleteColumn(), transient=True
            )
            self._p.__enter__()
            self._task = self._p.add_task(self.desc, total=self.total)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._p is not None:
            self._p.__exit__(*exc)

    def advance(self, n: int = 1) -> None:
        if self._p is not None:
            self._p.advance(self._task, n)
