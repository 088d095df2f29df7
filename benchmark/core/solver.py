"""The exact shortest plan to the goal score, by breadth-first search over (cell, items collected).

Walking over an item's cell picks it up whether wanted or not, and values may be negative, so the
search runs over the full state (cell, set of collected items); recall is an edge to
(start, nothing collected). Every step costs one, so the first state found whose inventory
reaches the goal is at the least depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from benchmark.constants import MAX_ITEMS, NUM_ACTIONS

_RECALL = NUM_ACTIONS - 1


@dataclass(frozen=True)
class Plan:
    """A shortest action sequence to the goal, and the item each step picks up (-1 for none)."""

    actions: np.ndarray  # (L,) int64
    picks: np.ndarray  # (L,) int64

    def __len__(self) -> int:
        return len(self.actions)


def solve(
    move: np.ndarray,
    item_cells: np.ndarray,
    item_values: np.ndarray,
    goal: float,
    pos: int,
    start: int,
    collected: np.ndarray | None = None,
    allow_recall: bool = True,
    max_steps: int = 1_000_000,
) -> Plan | None:
    """The shortest plan from ``pos`` with ``collected`` items already taken, or None if none
    reaches ``goal`` within ``max_steps``.

    ``move`` is the layout's (cells, 4) move table, ``item_cells`` and ``item_values`` give each
    item's flat cell and current value; ``start`` is where a recall leads.
    """
    n = len(item_cells)
    if n > MAX_ITEMS:
        raise ValueError(f"the solver handles at most {MAX_ITEMS} items, got {n}")
    cell_item = np.full(move.shape[0], -1, np.int64)
    cell_item[item_cells] = np.arange(n)
    mask0 = 0
    if collected is not None:
        for i in np.flatnonzero(collected):
            mask0 |= 1 << int(i)
    actions = _bfs(
        move,
        cell_item,
        np.asarray(item_values, np.float64),
        float(goal),
        int(pos),
        mask0,
        int(start),
        bool(allow_recall),
        int(max_steps),
    )
    if len(actions) == 1 and actions[0] < 0:
        return None
    picks = _replay_picks(move, cell_item, actions, int(pos), mask0, int(start))
    return Plan(actions=actions, picks=picks)


def _replay_picks(move, cell_item, actions, pos, mask, start) -> np.ndarray:
    picks = np.full(len(actions), -1, np.int64)
    for k, a in enumerate(actions.tolist()):
        if a == _RECALL:
            pos, mask = start, 0
            continue
        pos = int(move[pos, a])
        i = int(cell_item[pos])
        if i >= 0 and not (mask >> i) & 1:
            mask |= 1 << i
            picks[k] = i
    return picks


@numba.njit(cache=True)
def _bfs(move, cell_item, item_values, goal, src_cell, src_mask, start, allow_recall, max_steps):
    n = item_values.shape[0]
    m_count = 1 << n
    mask_sum = np.zeros(m_count)
    for m in range(1, m_count):
        low = m & -m
        i = 0
        while (1 << i) != low:
            i += 1
        mask_sum[m] = mask_sum[m ^ low] + item_values[i]
    empty = np.empty(0, np.int64)
    if mask_sum[src_mask] >= goal:
        return empty
    total = move.shape[0] * m_count
    parent = np.full(total, -1, np.int64)  # previous state * 8 + action; -2 for the source
    queue = np.empty(total, np.int64)
    src = src_cell * m_count + src_mask
    parent[src] = -2
    queue[0] = src
    head, tail, level_end, depth = 0, 1, 1, 0
    found = -1
    n_actions = 5 if allow_recall else 4
    while head < tail and found < 0:
        if head == level_end:
            depth += 1
            level_end = tail
        if depth >= max_steps:
            break
        s = queue[head]
        head += 1
        cell = s // m_count
        mask = s - cell * m_count
        for a in range(n_actions):
            if a == 4:
                c2, m2, pick = start, 0, False
            else:
                c2 = move[cell, a]
                i = cell_item[c2]
                pick = i >= 0 and ((mask >> i) & 1) == 0
                m2 = mask | (1 << i) if pick else mask
            s2 = c2 * m_count + m2
            if parent[s2] != -1:
                continue
            parent[s2] = s * 8 + a
            if pick and mask_sum[m2] >= goal:
                found = s2
                break
            queue[tail] = s2
            tail += 1
    if found < 0:
        return np.full(1, -1, np.int64)
    length = 0
    s = found
    while parent[s] != -2:
        length += 1
        s = parent[s] // 8
    out = np.empty(length, np.int64)
    s = found
    for k in range(length - 1, -1, -1):
        out[k] = parent[s] % 8
        s = parent[s] // 8
    return out


@numba.njit(cache=True, nogil=True)
def solve_groups_from_start(
    move, cell_item, group_start, values, goal, order, bounds, max_steps, actions, picks, subg, lens
):
    """Shortest plans from the start, nothing collected, for groups of maps sharing a start and
    item cells (:func:`benchmark.experts.optimal_plans` sets it up).

    The search from (start, nothing collected) visits states in an order fixed by the start and
    the item cells, never by the values, and a recall leads back to that very source, so only
    moves are searched: each group is searched once, every map taking the first state found
    that reaches its goal (the state where :func:`solve` stops). Writes ``actions``, ``picks``,
    ``subg`` (the next pick at each step) and ``lens`` of each map's row.
    """
    shift = 0  # state s = mask << shift | cell: no division to take it apart
    while (1 << shift) < move.shape[0]:
        shift += 1
    cell_mask = (1 << shift) - 1
    n_masks = 1 << values.shape[1]
    # parent[s] = previous state << 3 | action; -1: not reached yet, -2: the source.
    parent = np.full(n_masks << shift, -1, np.int32)
    queue = np.empty(n_masks << shift, np.int32)
    picked_mask = np.zeros(n_masks, np.bool_)  # a pickup already reached this item set
    for g in range(len(bounds) - 1):
        members = order[bounds[g] : bounds[g + 1]]
        k = len(members)
        ci = cell_item[g]
        cell_bit = np.zeros(len(ci), np.int64)  # 1 << item index at each item's cell
        for c in range(len(ci)):
            if ci[c] >= 0:
                cell_bit[c] = 1 << ci[c]
        start = group_start[g]
        mask_sum = np.zeros((k, n_masks))
        for j in range(k):
            v = values[members[j]]
            for m in range(1, n_masks):
                low = m & -m
                i = 0
                while (1 << i) != low:
                    i += 1
                mask_sum[j, m] = mask_sum[j, m ^ low] + v[i]
        found = np.full(k, -1, np.int64)
        pending = 0
        for j in range(k):
            if mask_sum[j, 0] >= goal:
                lens[members[j]] = 0
            else:
                pending += 1
        src = start  # mask 0
        parent[src] = -2
        queue[0] = src
        head, tail, level_end, depth = 0, 1, 1, 0
        while head < tail and pending > 0:
            if head == level_end:
                depth += 1
                level_end = tail
            if depth >= max_steps:
                break
            s = queue[head]
            head += 1
            mask = s >> shift
            cell = s & cell_mask
            # Moves only: a recall leads to (start, nothing collected), the source itself.
            for a in range(4):
                c2 = move[cell, a]
                new_bit = cell_bit[c2] & ~mask  # the item picked up there, if any
                m2 = mask | new_bit
                s2 = (m2 << shift) | c2
                if parent[s2] != -1:
                    continue
                parent[s2] = (s << 3) | a
                queue[tail] = s2
                tail += 1
                if new_bit != 0 and not picked_mask[m2]:
                    # The first pickup of this item set: later ones cannot end any search first.
                    picked_mask[m2] = True
                    for j in range(k):
                        if found[j] < 0 and lens[members[j]] < 0 and mask_sum[j, m2] >= goal:
                            found[j] = s2
                            pending -= 1
        for j in range(k):
            if found[j] < 0:
                continue
            b = members[j]
            length = 0
            s = found[j]
            while parent[s] != -2:
                length += 1
                s = parent[s] >> 3
            s = found[j]
            for q in range(length - 1, -1, -1):
                actions[b, q] = parent[s] & 7
                s = parent[s] >> 3
            lens[b] = length
            pos, mask = start, 0  # replay for the pickups, as benchmark.core.solver._replay_picks
            for q in range(length):
                a = actions[b, q]
                if a == 4:
                    pos, mask = start, 0
                    continue
                pos = move[pos, a]
                i = ci[pos]
                if i >= 0 and ((mask >> i) & 1) == 0:
                    mask |= 1 << i
                    picks[b, q] = i
            nxt = -2  # SUBGOAL_NONE
            for q in range(length - 1, -1, -1):
                if picks[b, q] >= 0:
                    nxt = picks[b, q]
                subg[b, q] = nxt
        for q in range(tail):
            parent[queue[q]] = -1
        picked_mask[:] = False
