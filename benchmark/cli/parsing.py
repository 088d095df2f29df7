"""What every ``recallgrid`` command shares: a parser whose errors are one line, argument types
that check ranges, "did you mean" suggestions, and the user errors a command reports.

A user error is one line on stderr, ``recallgrid CMD: error: <what> ...``, naming the argument,
file or field and what was expected, and exit code 2; never a traceback.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NoReturn

RECORDING_SUFFIXES = (".mcap", ".rrd", ".mcap.part", ".rrd.part")


def one_line(text: str) -> str:
    """``text`` with its lines joined by "; " (a message fit for one line of stderr)."""
    return "; ".join(s.strip() for s in str(text).splitlines() if s.strip())


def suggest(value: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``choices``, or ``""``."""
    close = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def fail(prog: str, message: str) -> int:
    """Print a user error as one line on stderr; exit code 2."""
    print(f"{prog}: error: {one_line(message)}", file=sys.stderr)
    return 2


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no usage block) and whose invalid choices
    come with the closest valid one."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        choices = action.choices
        if choices is None or value in choices:
            return
        names = [str(c) for c in choices]
        raise argparse.ArgumentError(
            action,
            f"invalid choice {value!r}{suggest(value, names)} (expected one of {', '.join(names)})",
        )


def int_range(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[lo, hi]`` (``hi=None``: no upper bound)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            want = f"within {lo}-{hi}" if hi is not None else f"at least {lo}"
            raise argparse.ArgumentTypeError(f"must be {want}, got {v}")
        return v

    parse.__name__ = "integer"
    return parse


def float_above(lo: float, inclusive: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number above ``lo`` (or at least ``lo``)."""
    want = (
        f"a number at least {lo:g}"
        if inclusive
        else "a positive number"
        if lo == 0
        else f"a number above {lo:g}"
    )

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not ((v >= lo) if inclusive else (v > lo)) or v == float("inf"):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text}")
        return v

    parse.__name__ = "number"
    return parse


positive_float = float_above(0.0)
non_negative_float = float_above(0.0, inclusive=True)


def existing_file(text: str) -> Path:
    """An argparse ``type``: a path to an existing file."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a file, got the folder {text}")
    if not p.exists():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    return p


def existing_dir(text: str) -> Path:
    """An argparse ``type``: a path to an existing folder."""
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"no such folder: {text}")
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a folder, got the file {text}")
    return p


def recording_file(text: str) -> Path:
    """An argparse ``type``: an existing ``.mcap`` / ``.rrd`` recording (or its ``.part``)."""
    p = existing_file(text)
    if not p.name.endswith(RECORDING_SUFFIXES):
        raise argparse.ArgumentTypeError(
            f"expected a recording ({', '.join(RECORDING_SUFFIXES)}), got {text}"
        )
    return p


def new_file(text: str) -> Path:
    """An argparse ``type``: a file to write, in a folder that exists."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a file name, got the folder {text}")
    if not p.parent.is_dir():
        raise argparse.ArgumentTypeError(f"no such folder: {p.parent} (create it first)")
    return p


def out_dir(text: str) -> Path:
    """An argparse ``type``: a folder to write into (it may not exist yet; not a file)."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"expected a folder, got the file {text}")
    return p


def user_errors() -> tuple[type[BaseException], ...]:
    """The exceptions a command reports as a user error (a bad submission, layout, evaluation
    set, recording or dataset; a path the user gave that is missing or unreadable)."""
    from benchmark.datasets.spec import DatasetError
    from benchmark.maps.layouts import LayoutError
    from benchmark.policies.architectures import CheckpointError
    from benchmark.policies.submission import SubmissionError
    from benchmark.scoring import EvalSetError, PolicyFailure, ResumeError, SandboxUnavailable

    return (
        SubmissionError,
        CheckpointError,
        PolicyFailure,
        SandboxUnavailable,
        ResumeError,
        EvalSetError,
        LayoutError,
        DatasetError,
        FileNotFoundError,
        FileExistsError,
        PermissionError,
        IsADirectoryError,
        NotADirectoryError,
    )


def describe(e: BaseException) -> str:
    """A user error's message: for a file system error, what happened to which path."""
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"{e.strerror}: {e.filename}"
    return str(e) or type(e).__name__


def run_reporting(prog: str, fn: Callable[[], int]) -> int:
    """``fn()``'s exit code, or 2 with the one-line message of a user error it raised."""
    try:
        return int(fn())
    except user_errors() as e:
        return fail(prog, describe(e))
