"""Pictures of a state: ANSI text and RGB arrays. Reads the state; changes nothing."""

from __future__ import annotations

import numpy as np

from benchmark.constants import ITEM_TYPES, TYPE_TO_ITEM_CHAR, WALL
from benchmark.core.rules import State

# RGB per item type, and the board's own colours.
TYPE_COLORS = np.array(
    [[220, 50, 47], [240, 200, 40], [250, 130, 20], [170, 20, 90], [110, 60, 170]], np.uint8
)
FLOOR_RGB = np.array([235, 235, 228], np.uint8)
WALL_RGB = np.array([60, 60, 70], np.uint8)
START_RGB = np.array([170, 210, 255], np.uint8)
AGENT_RGB = np.array([20, 120, 60], np.uint8)

_ANSI_TYPE = ("31", "33", "38;5;208", "35", "34")


def text_grid(state: State, b: int = 0) -> list[str]:
    """The board of slot ``b`` as rows of characters (agent '@', start 'S', items by letter)."""
    board = state.layout.board
    rows = [["." if not w else WALL for w in row] for row in board.walls]
    sr, sc = divmod(int(state.start[b]), board.cols)
    rows[sr][sc] = "S"
    for i, cell in enumerate(state.item_cells[b]):
        if state.present[b, i]:
            r, c = divmod(int(cell), board.cols)
            rows[r][c] = TYPE_TO_ITEM_CHAR[int(state.item_types[b, i])]
    r, c = divmod(int(state.pos[b]), board.cols)
    rows[r][c] = "@"
    return ["".join(row) for row in rows]


def status_line(state: State, b: int = 0) -> str:
    """Steps, inventory and the revealed values of slot ``b``."""
    known = [
        f"{ITEM_TYPES[t]}={state.values[b, t]:.2f}"
        for t in range(len(ITEM_TYPES))
        if state.known[b, t]
    ]
    return (
        f"step {int(state.steps[b])}/{state.layout.horizon}  "
        f"inventory {state.inventory[b]:.2f}/{state.layout.goal_score:g}  "
        f"recalls {int(state.recalls[b])}  known: {', '.join(known) or '-'}"
    )


def render_ansi(state: State, b: int = 0, color: bool = False) -> str:
    """A text frame of slot ``b``: the grid, then the status line."""
    lines = text_grid(state, b)
    if color:
        char_type = {v: k for k, v in TYPE_TO_ITEM_CHAR.items()}
        painted = []
        for line in lines:
            out = []
            for ch in line:
                if ch in char_type:
                    out.append(f"\x1b[1;{_ANSI_TYPE[char_type[ch]]}m{ch}\x1b[0m")
                elif ch == "@":
                    out.append("\x1b[1;32m@\x1b[0m")
                elif ch == WALL:
                    out.append("\x1b[90m#\x1b[0m")
                else:
                    out.append(ch)
            painted.append("".join(out))
        lines = painted
    return "\n".join([*lines, status_line(state, b)]) + "\n"


def render_rgb(state: State, b: int = 0, cell: int = 16) -> np.ndarray:
    """An RGB frame of slot ``b``: (rows * cell, cols * cell, 3) uint8."""
    board = state.layout.board
    tiles = np.where(board.walls[..., None], WALL_RGB, FLOOR_RGB).astype(np.uint8)
    sr, sc = divmod(int(state.start[b]), board.cols)
    tiles[sr, sc] = START_RGB
    img = np.repeat(np.repeat(tiles, cell, axis=0), cell, axis=1)
    pad = max(cell // 5, 1)

    def paint(flat: int, rgb: np.ndarray, inset: int) -> None:
        r, c = divmod(int(flat), board.cols)
        img[
            r * cell + inset : (r + 1) * cell - inset, c * cell + inset : (c + 1) * cell - inset
        ] = rgb

    for i, flat in enumerate(state.item_cells[b]):
        if state.present[b, i]:
            paint(flat, TYPE_COLORS[int(state.item_types[b, i])], pad)
    paint(state.pos[b], AGENT_RGB, pad + 1)
    return img
