"""Scoring: any submitted policy on the fixed evaluation sets, with the paper's metrics.

- :mod:`~benchmark.scoring.evalsets`: the committed, checksummed evaluation sets;
- :mod:`~benchmark.scoring.sandbox`: the policy's own process, its limits and failures;
- :mod:`~benchmark.scoring.play`: episodes of one submission played in an executor's worker;
- :mod:`~benchmark.scoring.scorer`: :func:`score`, the whole run, recorded as it goes;
- :mod:`~benchmark.scoring.resume`: a killed run continued from its recordings;
- :mod:`~benchmark.scoring.metrics`: the paper's four metrics and their intervals;
- :mod:`~benchmark.scoring.results`: ``summary.json``, ``episodes.parquet``, the printed table.

Nothing here is importable from inside a policy's process.
"""

from __future__ import annotations

from benchmark.scoring.evalsets import EVAL_MAPS, EvalSet, EvalSetError, load_evalset
from benchmark.scoring.metrics import summarize
from benchmark.scoring.results import format_table, rescore, versions, write_results
from benchmark.scoring.resume import ResumeError, run_meta
from benchmark.scoring.sandbox import Limits, PolicyFailure, SandboxUnavailable
from benchmark.scoring.scorer import score

__all__ = [
    "EVAL_MAPS",
    "EvalSet",
    "EvalSetError",
    "Limits",
    "PolicyFailure",
    "ResumeError",
    "SandboxUnavailable",
    "format_table",
    "load_evalset",
    "rescore",
    "run_meta",
    "score",
    "summarize",
    "versions",
    "write_results",
]
