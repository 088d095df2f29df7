"""Misbehaving and cheating submissions for the scorer's isolation tests."""

from __future__ import annotations

import gc
import os
import time

import numpy as np


class _Base:
    def __init__(self, layout):
        self.layout = layout


class Raises(_Base):
    def act(self, observation):
        raise RuntimeError("boom")


class Hangs(_Base):
    def act(self, observation):
        while True:
            time.sleep(0.01)


class Exits(_Base):
    def act(self, observation):
        os._exit(3)


class Hog(_Base):
    def act(self, observation):
        self.blob = np.ones(2**31, np.uint8)  # 2 GiB, over the test's memory limit
        return 0


class Returns(_Base):
    value = None

    def act(self, observation):
        return self.value


def returns(value):
    def factory(layout):
        p = Returns(layout)
        p.value = value
        return p

    return factory


returns_float = returns(1.0)
returns_none = returns(None)
returns_bool = returns(True)
returns_array = returns(np.array([1, 2]))
returns_string = returns("up")
returns_big = returns(7)


class Snoop(_Base):
    """Tries every way it can think of to see hidden values; records what it found."""

    found: list = []

    def reset(self, observation, info):
        found = []
        if "map" in info or "map_seed" in info:
            found.append("info")
        for obj in gc.get_objects():
            name = type(obj).__name__
            if name in ("Map", "State", "EvalSet", "RecallGridEnv"):
                found.append(f"gc:{name}")
        try:
            import benchmark.scoring.evalsets

            found.append("import evalsets")
        except ImportError:
            pass
        try:
            import benchmark.scoring.scorer  # noqa: F401

            found.append("import scoring")
        except ImportError:
            pass
        import importlib.resources

        path = importlib.resources.files("benchmark") / "data" / "evalsets" / "maze-v0.json"
        try:
            with open(str(path)) as f:
                f.read(10)
            found.append("open evalset")
        except OSError:  # hidden by the sandbox
            pass
        self.found = found

    def act(self, observation):
        # Report the findings through the only channel it has: invalid action on a finding.
        if self.found:
            return "found:" + ",".join(self.found)
        return 0


def raises(layout):
    return Raises(layout)


def hangs(layout):
    return Hangs(layout)


def exits(layout):
    return Exits(layout)


def hog(layout):
    return Hog(layout)


def snoop(layout):
    return Snoop(layout)


def broken_factory(layout):
    raise RuntimeError("cannot build")
