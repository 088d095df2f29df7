"""The wire format between the scorer and a policy process: fixed binary frames, no pickle.

Scorer to policy: a 5-byte header (kind, payload length) and the payload: a layout name
(``LOAD``), an observation as the bytes of one fixed C record (``RESET``, ``ACT``; the record
layout is :func:`benchmark.core.observation.record_dtype` of the layout, the same on both
sides), or nothing (``CLOSE``). Policy to scorer: a fixed 24-byte frame (kind, text length, two
int64 fields) followed by at most ``MAX_TEXT`` bytes of UTF-8 text. The scorer reads replies
without blocking, against its deadline, and validates every field before it uses one: a reply
that is late, half sent, too long or of the wrong kind is a failure of the policy, never of the
scorer.

Batched policies (``act_batch``) get one ``RESET_BATCH`` / ``ACT_BATCH`` frame per step with the
records of every map of the lockstep run, and answer one ``ACTIONS`` frame: its length field
counts exactly ``16 * B`` bytes of int64 actions and subgoals, which the scorer checks.
"""

from __future__ import annotations

import struct

import numpy as np

from benchmark.core.interface import OBS_KEYS

# Scorer -> policy
LOAD, RESET, ACT, CLOSE, RESET_BATCH, ACT_BATCH = 1, 2, 3, 4, 5, 6
REQUEST = struct.Struct("<BI")  # kind, payload length
# Policy -> scorer
READY, DONE, ACTION, ERROR, LOAD_ERROR, INVALID, JAILED, ACTIONS = 1, 2, 3, 4, 5, 6, 7, 8
REPLY = struct.Struct("<BxxxIqq")  # kind, text length, a, b
MAX_TEXT = 2048  # bytes of an error text; longer is cut by the sender, refused by the reader
MAX_BATCH = 4096  # observations in one batched frame
READY_SUBGOALS, READY_PRIVILEGED, READY_BATCHED = 1, 2, 4  # flags in a READY frame's ``a``


def encode_observation(observation: dict[str, np.ndarray], dtype: np.dtype) -> bytes:
    """The record bytes of one observation dict."""
    base = observation["position"].base  # the single env's observations: views of one record
    if (
        isinstance(base, np.ndarray)
        and base.dtype == dtype
        and base.shape == ()
        and all(observation[k].base is base for k in OBS_KEYS)
    ):
        return base.tobytes()
    record = np.zeros((), dtype)
    for k in OBS_KEYS:
        record[k] = observation[k]
    return record.tobytes()


def decode_observation(data: bytes, dtype: np.dtype) -> dict[str, np.ndarray]:
    """An observation dict of read-only views of ``data`` (which must be ``dtype.itemsize``)."""
    if len(data) != dtype.itemsize:
        raise ValueError(f"observation of {len(data)} bytes, expected {dtype.itemsize}")
    record = np.frombuffer(data, dtype, count=1)[0]
    return {k: record[k] for k in OBS_KEYS}


def request(kind: int, payload: bytes = b"") -> bytes:
    """One scorer-to-policy frame."""
    return REQUEST.pack(kind, len(payload)) + payload


def reply(kind: int, a: int = 0, b: int = 0, text: str = "") -> bytes:
    """One policy-to-scorer frame (the text cut to ``MAX_TEXT`` bytes)."""
    raw = text.encode("utf-8", "replace")[:MAX_TEXT]
    return REPLY.pack(kind, len(raw), a, b) + raw


def encode_batch(observations: dict[str, np.ndarray], dtype: np.dtype) -> bytes:
    """The records of a batch of observations (leading axis ``B``), one after another."""
    records = np.zeros(len(observations["position"]), dtype)
    for k in OBS_KEYS:
        records[k] = observations[k]
    return records.tobytes()


def decode_batch(data: bytes, dtype: np.dtype) -> dict[str, np.ndarray]:
    """A batch observation dict of read-only views of ``data`` (whole records only)."""
    if len(data) % dtype.itemsize or not 0 < len(data) // dtype.itemsize <= MAX_BATCH:
        raise ValueError(f"a batch of {len(data)} bytes: not 1-{MAX_BATCH} records")
    records = np.frombuffer(data, dtype)
    return {k: records[k] for k in OBS_KEYS}


def actions_reply(actions: np.ndarray, subgoals: np.ndarray) -> bytes:
    """The ACTIONS frame of a batch: ``B`` int64 actions, then ``B`` int64 subgoals."""
    body = actions.astype("<i8").tobytes() + subgoals.astype("<i8").tobytes()
    return REPLY.pack(ACTIONS, len(body), len(actions), 0) + body
