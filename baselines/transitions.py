"""Upper and lower transitions: the two rewards of the paper, and the expert datasets cut into
subgoal segments for behavioural cloning and offline CQL.

Upper transition: (features, mask, choice, R_u, next features, next mask, done), one per subgoal
segment. Lower transition: (cell, goal cell, action, R_l, next cell, done), one per step.

- R_u = sum of the segment's rewards + 0.1 gs (eq. 1), or gs alone for the "MR" methods, where
  gs is the change of inventory over the segment divided by the goal score.
- R_l = 1[the subgoal is reached] + 0.1 r (eq. 2).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.features import cells, upper_features, upper_mask
from baselines.methods import Method
from benchmark import datasets
from benchmark.maps.layouts import Layout

Batch = dict[str, np.ndarray]
RECALL = 4


def upper_reward(method: Method, reward_sum: np.ndarray, progress: np.ndarray) -> np.ndarray:
    """R_u of segments: ``progress`` is gs, the inventory change over the goal score."""
    if method.upper_reward == "progress":
        return progress
    return reward_sum + 0.1 * progress


def lower_reward(reached: np.ndarray, reward: np.ndarray) -> np.ndarray:
    """R_l of steps."""
    return reached.astype(np.float32) + 0.1 * reward


def load_expert(
    layout: Layout, expert: str, episodes: int, progress: bool = False
) -> datasets.Dataset:
    """The expert dataset of ``layout``, built into the cache first if it is not there."""
    dataset_id = f"recallgrid/{layout.name}/{expert}-v{layout.version}"
    try:
        ds = datasets.load(dataset_id)
    except datasets.DatasetError:
        if progress:
            print(f"{dataset_id} is not in the cache: building it (deterministic)")
        datasets.build(dataset_id, episodes=max(episodes, datasets.DEFAULT_EPISODES))
        ds = datasets.load(dataset_id)
    if len(ds) < episodes:
        raise datasets.DatasetError(
            f"{ds.path}: {len(ds)} episodes, training asks for {episodes}; rebuild it larger"
        )
    return ds


def expert_transitions(
    layout: Layout, method: Method, ds: datasets.Dataset, episodes: int, period: int
) -> tuple[Batch, Batch]:
    """(upper, lower) transitions of the first ``episodes`` episodes of an expert dataset.

    The expert's subgoal labels the upper choice; with an extra upper choice (IP, RH) an expert
    recall is that choice, a segment of its own. Recall steps leave the lower policy's data
    when it may not recall.
    """
    cols: dict[str, Any] = ds.step_arrays()
    ep = cols["episode_id"]
    rows = int(np.searchsorted(ep, episodes))
    obs = {k: v[:rows] for k, v in cols["observation"].items()}
    ep = ep[:rows]
    action, reward = cols["action"][:rows], cols["reward"][:rows].astype(np.float32)
    subgoal, picked = cols["subgoal"][:rows], cols["picked"][:rows]
    inventory = cols["inventory"][:rows]
    n, bcols = layout.board.num_items, layout.board.cols
    goal_score = max(float(layout.goal_score), 1.0)

    is_recall = action == RECALL
    extra_recall = is_recall & (method.upper_extra != "none")
    choice = np.where(extra_recall, n, subgoal)
    last = np.ones(rows, bool)
    last[:-1] = ep[1:] != ep[:-1]
    first = np.ones(rows, bool)
    first[1:] = ep[1:] != ep[:-1]
    nxt = np.minimum(np.arange(rows) + 1, rows - 1)

    # Lower: one transition per step.
    pos, start = cells(obs["position"], bcols), cells(obs["start"], bcols)
    item_cell = cells(obs["item_positions"], bcols)
    goal_cell = np.where(choice < n, item_cell[np.arange(rows), np.clip(choice, 0, n - 1)], start)
    reached = np.where(choice < n, picked == choice, is_recall)
    keep = (choice >= 0) & ~(is_recall & ~np.bool_(method.lower_recall))
    keep &= ~(extra_recall & (method.upper_extra == "recall"))
    lower = {
        "pos": pos,
        "goal": goal_cell,
        "action": action,
        "reward": lower_reward(reached, reward),
        "next_pos": pos[nxt],
        "done": reached | last,
    }
    lower = {k: v[keep] for k, v in lower.items()}

    # Upper: one transition per segment.
    feats = upper_features(layout, obs)
    mask = upper_mask(obs, method.upper_extra)
    inv_before = np.where(first, 0.0, np.roll(inventory, 1))
    starts, ends = _segments(choice, reached, first, last, period)
    ok = (choice[starts] >= 0) & mask[starts, np.clip(choice[starts], 0, n)]
    starts, ends = starts[ok], ends[ok]
    csum = np.concatenate([[0.0], np.cumsum(reward, dtype=np.float64)])
    reward_sum = csum[ends + 1] - csum[starts]
    progress = (inventory[ends] - inv_before[starts]) / goal_score
    done = last[ends]
    nxt_row = np.minimum(ends + 1, rows - 1)
    upper = {
        "x": feats[starts],
        "mask": mask[starts],
        "action": choice[starts],
        "reward": upper_reward(method, reward_sum, progress).astype(np.float32),
        "next_x": feats[nxt_row],
        "next_mask": mask[nxt_row],
        "done": done,
    }
    return upper, lower


def _segments(
    choice: np.ndarray, reached: np.ndarray, first: np.ndarray, last: np.ndarray, period: int
) -> tuple[np.ndarray, np.ndarray]:
    """(first row, last row) of each subgoal segment, as the controller would cut them."""
    starts, ends = [], []
    t0 = 0
    for t in range(len(choice)):
        if first[t]:
            t0 = t
        end = last[t] or reached[t] or t - t0 + 1 >= period or choice[t + 1] != choice[t]
        if end:
            starts.append(t0)
            ends.append(t)
            t0 = t + 1
    return np.array(starts, np.int64), np.array(ends, np.int64)
