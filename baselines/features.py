"""What the two policies read, computed from observations only (batched, leading axis B).

The upper policy reads the paper's full observation (§3.2): the agent's position, the item
locations, their values if known, their histories and whether each is still on the board. Item
locations enter as shortest-path distances from the agent and from the start, computed from the
observed walls (the layout's distance table is a function of those walls), and values are
divided by the goal score: the encoding is ours, the information is the observation's.

The lower policy reads the agent's cell and its subgoal's cell (integer indices for embeddings).
"""

from __future__ import annotations

import numpy as np

from benchmark.maps.layouts import Layout

PER_ITEM = 14  # features per item slot
GLOBAL = 5  # features of the whole state
VALUE_CLIP = 5.0  # values / goal score are clipped to +-VALUE_CLIP


def cells(positions: np.ndarray, cols: int) -> np.ndarray:
    """(..., 2) (row, col) -> (...) cell index."""
    return positions[..., 0] * cols + positions[..., 1]


def upper_dim(layout: Layout) -> int:
    return layout.board.num_items * PER_ITEM + GLOBAL


def upper_features(layout: Layout, obs: dict[str, np.ndarray]) -> np.ndarray:
    """(B, upper_dim) float32 features of a batch of observations."""
    board = layout.board
    cols = board.cols
    goal = max(float(layout.goal_score), 1.0)
    pos = cells(obs["position"], cols)  # (B,)
    start = cells(obs["start"], cols)  # (B,)
    item = cells(obs["item_positions"], cols)  # (B, N)
    types = obs["item_types"]  # (B, N)
    b = np.arange(len(pos))[:, None]
    known = obs["known_types"][b, types].astype(np.float32)  # (B, N)
    hist = obs["history"][b, types] / goal  # (B, N, H)
    last = hist[..., -1]
    value = np.where(known > 0, obs["known_values"][b, types] / goal, last)
    horizon = float(layout.horizon)
    d_agent = board.dist[pos[:, None], item] / horizon
    d_start = board.dist[start[:, None], item] / horizon
    per_item = np.stack(
        [
            obs["items_present"].astype(np.float32),
            known,
            value,
            last,
            hist.mean(-1),
            hist.std(-1),
            (hist[..., -1] - hist[..., 0]) / hist.shape[-1],
            d_agent,
            d_start,
        ],
        axis=-1,
    )
    onehot = np.eye(5, dtype=np.float32)[types]  # (B, N, 5)
    per_item = np.concatenate([np.clip(per_item, -VALUE_CLIP, VALUE_CLIP), onehot], axis=-1)
    inventory = obs["inventory"][:, 0] / goal
    glob = np.stack(
        [
            inventory,
            1.0 - inventory,
            obs["steps"][:, 0] / horizon,
            (pos == start).astype(np.float64),
            board.dist[pos, start] / horizon,
        ],
        axis=-1,
    )
    out = np.concatenate(
        [per_item.reshape(len(pos), -1), np.clip(glob, -VALUE_CLIP, VALUE_CLIP)], axis=1
    )
    return out.astype(np.float32)


def upper_mask(obs: dict[str, np.ndarray], extra: str) -> np.ndarray:
    """(B, N + 1) bool: the upper choices open now (items on the board, and the extra choice)."""
    present = obs["items_present"].astype(bool)
    away = np.any(obs["position"] != obs["start"], axis=-1)
    extra_ok = away if extra != "none" else np.zeros(len(present), bool)
    mask = np.concatenate([present, extra_ok[:, None]], axis=1)
    mask[~mask.any(axis=1), 0] = True  # nothing open (cannot happen in a live episode)
    return mask
