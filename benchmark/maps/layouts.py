"""Layout files: parse, print, validate, and compile to the arrays the rules use.

A layout file is a header of ``key: value`` lines, then ``grid:`` and the rows of an ASCII grid.
Lines starting with ``#`` above the first key are comments and are kept. See ``layouts/README.md``.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from benchmark import shipped_folder
from benchmark.constants import (
    FLOOR,
    ITEM_CHAR_TO_TYPE,
    LEGEND,
    MAX_ITEMS,
    MOVES,
    START,
    WALL,
)
from benchmark.maps.values import PROCESS_PARAMS, PROCESSES, ProcessSet

LAYOUT_NAMES = ("maze", "no_walls", "cross", "unbalanced_cross")  # their -v0, named bare
# Every version of the built-in layouts: -v0 (the first release) and -v1 (calibrated to the
# paper's own greedy figures by scripts/calibrate_v1.py). A layout's key is its bare name in
# -v0, ``<name>-v<N>`` after (``Layout.key``): the key names its evaluation set, gymnasium id
# and score rows.
VERSIONS = (0, 1)
V1_LAYOUTS = tuple(f"{n}-v1" for n in LAYOUT_NAMES)
BUILTIN_LAYOUTS = LAYOUT_NAMES + V1_LAYOUTS
LAYOUT_GROUPS = {"all": LAYOUT_NAMES, "all-v1": V1_LAYOUTS}  # what scoring takes beside a key
VALUE_SCHEMES = ("standard", "unbalanced")

# Header keys in file order; (name, kind). Process parameters follow as "<process>.<param>".
_HEADER: tuple[tuple[str, str], ...] = (
    ("name", "str"),
    ("version", "int"),
    ("horizon", "int"),
    ("goal_score", "float"),
    ("history_length", "int"),
    ("random_start", "bool"),
    ("random_item_values", "bool"),
    ("random_item_positions", "bool"),
    ("value_scheme", "str"),
    ("processes", "names"),
    ("level", "range"),
    ("jackpot", "range"),
)


class LayoutError(ValueError):
    """A malformed layout file; the message names the file, line and column."""

    def __init__(self, path: str, line: int, col: int, message: str) -> None:
        self.path, self.line, self.col = path, line, col
        super().__init__(f"{path}:{line}:{col}: {message}")


@dataclass(frozen=True)
class Board:
    """A layout's grid compiled to flat-cell arrays (cell = row * cols + col)."""

    rows: int
    cols: int
    walls: np.ndarray  # (rows, cols) bool
    move: np.ndarray  # (rows * cols, 4) int64: the cell each move leads to (itself when blocked)
    dist: np.ndarray  # (rows * cols, rows * cols) int64: shortest-path steps, -1 if unreachable
    start_cell: int  # the 'S' cell
    item_cells: np.ndarray  # (num_items,) int64, row-major order of the grid
    item_types: np.ndarray  # (num_items,) int64
    free_cells: np.ndarray  # (k,) int64: floor cells reachable from S holding no item

    @property
    def num_cells(self) -> int:
        return self.rows * self.cols

    @property
    def num_items(self) -> int:
        return len(self.item_cells)


@dataclass(frozen=True)
class Layout:
    """A parsed layout file. ``str(layout)`` is the canonical file text."""

    name: str
    version: int
    horizon: int
    goal_score: float
    history_length: int
    random_start: bool
    random_item_values: bool
    random_item_positions: bool
    value_scheme: str
    processes: tuple[str, ...]
    level: tuple[float, float]  # each type's level (mean or starting value) ~ U(level)
    jackpot: tuple[float, float]  # unbalanced scheme: the jackpot type's current value ~ U(jackpot)
    params: dict[str, float] = field(hash=False)  # "<process>.<param>" -> value
    grid: tuple[str, ...] = ()
    comments: tuple[str, ...] = ()
    source: str = "<string>"

    def __str__(self) -> str:
        return format_layout(self)

    @property
    def key(self) -> str:
        """The layout's name in -v0, ``<name>-v<version>`` after: e.g. ``cross``, ``cross-v1``."""
        return layout_key(self.name, self.version)

    @cached_property
    def board(self) -> Board:
        return _compile(self.grid)

    def process_params(self, process: str) -> dict[str, float]:
        """The parameters of one value process, without the prefix."""
        return {p: self.params[f"{process}.{p}"] for p in PROCESS_PARAMS[process]}

    @cached_property
    def value_processes(self) -> ProcessSet:
        """The layout's processes (in ``processes`` order) with their parameters."""
        return ProcessSet.of({p: self.process_params(p) for p in self.processes})


def _fmt_number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def format_layout(layout: Layout) -> str:
    """The canonical text of a layout; parsing it gives the same layout back."""
    out = list(layout.comments)
    for key, kind in _HEADER:
        v = getattr(layout, key)
        if kind == "bool":
            s = "true" if v else "false"
        elif kind == "names":
            s = " ".join(v)
        elif kind == "range":
            s = f"{_fmt_number(v[0])} {_fmt_number(v[1])}"
        elif kind == "float":
            s = _fmt_number(v)
        else:
            s = str(v)
        out.append(f"{key}: {s}")
    for process in layout.processes:
        for p in PROCESS_PARAMS[process]:
            out.append(f"{process}.{p}: {_fmt_number(layout.params[f'{process}.{p}'])}")
    out.append("grid:")
    out.extend(layout.grid)
    return "\n".join(out) + "\n"


def parse_layout(text: str, source: str = "<string>") -> Layout:
    """Parse layout text; raise :class:`LayoutError` naming line and column on any defect."""
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    comments: list[str] = []
    values: dict[str, tuple[str, int]] = {}  # key -> (raw value, line number)
    grid_at: int | None = None
    for i, line in enumerate(lines, start=1):
        if line.startswith("#") and not values:
            comments.append(line)
            continue
        if line.strip() == "grid:":
            grid_at = i
            break
        if not line.strip():
            raise LayoutError(source, i, 1, "blank line in the header (expected 'key: value')")
        key, sep, raw = line.partition(":")
        if not sep:
            raise LayoutError(source, i, 1, f"expected 'key: value' or 'grid:', got {line!r}")
        key = key.strip()
        if key in values:
            raise LayoutError(
                source, i, 1, f"duplicate key {key!r} (first given on line {values[key][1]})"
            )
        values[key] = (raw.strip(), i)
    if grid_at is None:
        raise LayoutError(source, len(lines) + 1, 1, "missing 'grid:' line")

    def get(key: str, kind: str) -> object:
        if key not in values:
            raise LayoutError(source, grid_at, 1, f"missing header key {key!r}")
        raw, ln = values[key]
        col = lines[ln - 1].index(":") + 3
        return _convert(raw, kind, source, ln, col, key)

    header = {key: get(key, kind) for key, kind in _HEADER}
    processes: tuple[str, ...] = header["processes"]  # type: ignore[assignment]
    for proc in processes:
        if proc not in PROCESSES:
            raw, ln = values["processes"]
            raise LayoutError(
                source, ln, 1, f"unknown process {proc!r} (expected one of {', '.join(PROCESSES)})"
            )
    if not processes:
        raise LayoutError(source, values["processes"][1], 1, "'processes' lists no process")
    for k, proc in enumerate(processes):
        if proc in processes[:k]:
            raise LayoutError(source, values["processes"][1], 1, f"process {proc!r} listed twice")
    if header["value_scheme"] not in VALUE_SCHEMES:
        raise LayoutError(
            source,
            values["value_scheme"][1],
            1,
            f"unknown value_scheme {header['value_scheme']!r} (expected one of {VALUE_SCHEMES})",
        )
    for key in ("horizon", "history_length"):
        if header[key] < 1:  # type: ignore[operator]
            raise LayoutError(source, values[key][1], 1, f"{key!r} must be at least 1")
    params: dict[str, float] = {}
    wanted = {f"{proc}.{p}" for proc in processes for p in PROCESS_PARAMS[proc]}
    known = {k for k, _ in _HEADER}
    for key, (_raw, ln) in values.items():
        if key in known:
            continue
        if key not in wanted:
            raise LayoutError(source, ln, 1, f"unknown header key {key!r}")
        params[key] = get(key, "float")  # type: ignore[assignment]
    for key in sorted(wanted - params.keys()):
        raise LayoutError(source, grid_at, 1, f"missing header key {key!r}")

    grid = tuple(lines[grid_at:])
    _check_grid(grid, source, grid_at)
    return Layout(
        **header,  # type: ignore[arg-type]
        params=params,
        grid=grid,
        comments=tuple(comments),
        source=source,
    )


def _convert(raw: str, kind: str, source: str, line: int, col: int, key: str) -> object:
    try:
        if kind == "str":
            if not raw:
                raise ValueError
            return raw
        if kind == "int":
            return int(raw)
        if kind == "float":
            return float(raw)
        if kind == "bool":
            return {"true": True, "false": False}[raw]
        if kind == "names":
            return tuple(raw.split())
        if kind == "range":
            lo, hi = (float(x) for x in raw.split())
            if lo > hi:
                raise ValueError
            return (lo, hi)
    except (ValueError, KeyError):
        pass
    expected = {
        "str": "a non-empty word",
        "int": "an integer",
        "float": "a number",
        "bool": "'true' or 'false'",
        "range": "two numbers 'low high' with low <= high",
    }[kind]
    raise LayoutError(source, line, col, f"bad value {raw!r} for {key!r} (expected {expected})")


def _check_grid(grid: tuple[str, ...], source: str, grid_at: int) -> None:
    if not grid:
        raise LayoutError(source, grid_at + 1, 1, "empty grid")
    width = len(grid[0])
    allowed = {WALL, FLOOR, START, *ITEM_CHAR_TO_TYPE}
    starts, items = [], []
    for r, row in enumerate(grid):
        ln = grid_at + 1 + r
        if len(row) != width:
            raise LayoutError(
                source,
                ln,
                min(len(row), width) + 1,
                f"ragged row: {len(row)} tiles, expected {width}",
            )
        for c, ch in enumerate(row):
            if ch not in allowed:
                raise LayoutError(source, ln, c + 1, f"unknown tile {ch!r} (legend: {LEGEND})")
            if ch == START:
                starts.append((r, c))
            elif ch in ITEM_CHAR_TO_TYPE:
                items.append((r, c))
    if not starts:
        raise LayoutError(source, grid_at + 1, 1, f"no start cell {START!r} in the grid")
    if len(starts) > 1:
        r, c = starts[1]
        raise LayoutError(source, grid_at + 1 + r, c + 1, f"a second start cell {START!r}")
    if not items:
        raise LayoutError(source, grid_at + 1, 1, "no item in the grid")
    if len(items) > MAX_ITEMS:
        r, c = items[MAX_ITEMS]
        raise LayoutError(source, grid_at + 1 + r, c + 1, f"more than {MAX_ITEMS} items")
    reach = _reachable(grid, starts[0])
    for r, c in items:
        if (r, c) not in reach:
            raise LayoutError(
                source, grid_at + 1 + r, c + 1, f"item {grid[r][c]!r} unreachable from the start"
            )


def _reachable(grid: tuple[str, ...], origin: tuple[int, int]) -> set[tuple[int, int]]:
    rows, cols = len(grid), len(grid[0])
    seen = {origin}
    todo = deque([origin])
    while todo:
        r, c = todo.popleft()
        for dr, dc in MOVES:
            n = (r + dr, c + dc)
            if 0 <= n[0] < rows and 0 <= n[1] < cols and grid[n[0]][n[1]] != WALL and n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def _compile(grid: tuple[str, ...]) -> Board:
    rows, cols = len(grid), len(grid[0])
    walls = np.array([[ch == WALL for ch in row] for row in grid], dtype=bool)
    n = rows * cols
    move = np.empty((n, 4), dtype=np.int64)
    for r in range(rows):
        for c in range(cols):
            for a, (dr, dc) in enumerate(MOVES):
                nr, nc = r + dr, c + dc
                blocked = not (0 <= nr < rows and 0 <= nc < cols) or walls[nr, nc]
                move[r * cols + c, a] = r * cols + c if blocked else nr * cols + nc
    dist = np.full((n, n), -1, dtype=np.int64)
    for src in range(n):
        if walls.flat[src]:
            continue
        dist[src, src] = 0
        todo = deque([src])
        while todo:
            cell = todo.popleft()
            for nxt in move[cell]:
                if dist[src, nxt] < 0:
                    dist[src, nxt] = dist[src, cell] + 1
                    todo.append(nxt)
    start = next(
        r * cols + c for r, row in enumerate(grid) for c, ch in enumerate(row) if ch == START
    )
    items = [
        (r * cols + c, ITEM_CHAR_TO_TYPE[ch])
        for r, row in enumerate(grid)
        for c, ch in enumerate(row)
        if ch in ITEM_CHAR_TO_TYPE
    ]
    item_cells = np.array([cell for cell, _ in items], dtype=np.int64)
    free = [
        cell for cell in range(n) if dist[start, cell] >= 0 and cell not in set(item_cells.tolist())
    ]
    for arr in (walls, move, dist, item_cells):
        arr.setflags(write=False)
    return Board(
        rows=rows,
        cols=cols,
        walls=walls,
        move=move,
        dist=dist,
        start_cell=int(start),
        item_cells=item_cells,
        item_types=np.array([t for _, t in items], dtype=np.int64),
        free_cells=np.array(free, dtype=np.int64),
    )


def layout_key(name: str, version: int) -> str:
    """``name`` for version 0, ``<name>-v<version>`` after."""
    return name if version == 0 else f"{name}-v{version}"


def split_key(key: str) -> tuple[str, int]:
    """(name, version) of a layout key: ``("cross", 0)`` for ``cross``, ``("cross", 1)`` for
    ``cross-v1``."""
    found = re.fullmatch(r"(.+?)-v(\d+)", key)
    return (found.group(1), int(found.group(2))) if found else (key, 0)


def version_layouts(version: int) -> tuple[str, ...]:
    """The keys of the built-in layouts of one version, in ``LAYOUT_NAMES`` order."""
    return tuple(layout_key(n, version) for n in LAYOUT_NAMES)


def builtin_key(name: str) -> str | None:
    """The key of the built-in layout ``name`` names (``Cross``, ``no-walls``, ``cross-v1``,
    ``cross-v0`` ...), or None."""
    found = re.fullmatch(r"(.+?)(?:[-_]v(\d+))?", str(name).lower())
    if found is None:
        return None
    base, version = found.group(1).replace("-", "_"), int(found.group(2) or 0)
    key = layout_key(base, version)
    return key if key in BUILTIN_LAYOUTS else None


def load_layout(name_or_path: str | Path) -> Layout:
    """A built-in layout by key (see ``BUILTIN_LAYOUTS``) or a layout file by path."""
    key = builtin_key(str(name_or_path))
    if key is not None:
        res = shipped_folder("benchmark.layout_files", "layouts") / f"{key}.txt"
        return parse_layout(res.read_text(encoding="utf-8"), source=f"layouts/{key}.txt")
    path = Path(name_or_path)
    if not path.exists():
        raise FileNotFoundError(
            f"no layout named {str(name_or_path)!r}: expected one of "
            f"{', '.join(BUILTIN_LAYOUTS)} or a path to a layout file"
        )
    return parse_layout(path.read_text(encoding="utf-8"), source=str(path))
