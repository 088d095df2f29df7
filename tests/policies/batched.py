"""Batched test submissions: greedy in lockstep, except for one planted fault."""

from __future__ import annotations

import numpy as np

from benchmark.experts import GreedyExpert


class RaisesAtStep3(GreedyExpert):
    def reset_batch(self, observations, info=None):
        super().reset_batch(observations, info)
        self.t = 0

    def act_batch(self, observations):
        self.t += 1
        if self.t > 3:
            raise RuntimeError("planted fault")
        return super().act_batch(observations)


class BadRow0(GreedyExpert):
    def act_batch(self, observations):
        actions = super().act_batch(observations).copy()
        actions[0] = 7
        return actions


def raises_at_step_3(layout):
    return RaisesAtStep3(layout)


def bad_row_0(layout):
    return BadRow0(layout)


__all__ = ["bad_row_0", "np", "raises_at_step_3"]
