"""The policy side of scoring: the protocol a submission follows, turning a submission string
into a policy, saved-policy architectures, and the policy process's main loop.

This package is all that runs inside a submitted policy's process; it never imports the scorer.
"""

from __future__ import annotations

from benchmark.policies.architectures import GROUP, CheckpointError, architectures, load_checkpoint
from benchmark.policies.protocol import (
    SUBGOAL_NONE,
    SUBGOAL_RECALL,
    Observation,
    Policy,
    has_subgoals,
)
from benchmark.policies.submission import (
    BUILTINS,
    SubmissionError,
    display_name,
    is_privileged,
    load_policy,
)

__all__ = [
    "BUILTINS",
    "GROUP",
    "SUBGOAL_NONE",
    "SUBGOAL_RECALL",
    "CheckpointError",
    "Observation",
    "Policy",
    "SubmissionError",
    "architectures",
    "display_name",
    "has_subgoals",
    "is_privileged",
    "load_checkpoint",
    "load_policy",
]
