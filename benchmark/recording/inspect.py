"""Looking into recordings: an episode table, a terminal replay, a trajectory PNG, the viewer.

Everything is read from the run's ``.mcap`` (given an ``.rrd``, the sibling ``.mcap`` of the same
run is read: it holds every field exactly, the ``.rrd`` is for the viewer).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from benchmark.constants import NUM_TYPES, SUBGOAL_NONE, SUBGOAL_RECALL
from benchmark.core.rules import SLOT_DTYPE, State
from benchmark.envs.render import TYPE_COLORS, render_ansi
from benchmark.maps.layouts import Layout
from benchmark.recording.episode import EpisodeLog, speed_of_path

RECALL = 4


def mcap_path(path: str | Path) -> Path:
    """The ``.mcap`` holding a run: the path itself, or the sibling of a ``.rrd``."""
    p = Path(path)
    name = p.name
    for suffix in (".rrd.part", ".rrd"):
        if name.endswith(suffix):
            sibling = p.with_name(name[: -len(suffix)] + ".mcap")
            if not sibling.exists() and Path(str(sibling) + ".part").exists():
                sibling = Path(str(sibling) + ".part")
            return sibling
    return p


def episode_table(episodes: list[EpisodeLog], title: str = "") -> Any:
    """A rich table of the episodes and their metrics."""
    from rich.table import Table

    table = Table(title=title or None)
    for col in ("#", "map", "seed", "policy", "status", "success", "steps", "optimal"):
        table.add_column(col, justify="right" if col not in ("policy", "status") else "left")
    for col in ("return", "recalls", "subgoals", "speed"):
        table.add_column(col, justify="right")
    for k, ep in enumerate(episodes):
        r = ep.record()
        speed = speed_of_path(r["success"], r["steps"], r["optimal_length"])
        table.add_row(
            str(k),
            str(r["map_index"]),
            str(r["map_seed"]),
            str(ep.meta.get("policy", "")),
            r["status"],
            "yes" if r["success"] else "no",
            str(r["steps"]),
            str(r["optimal_length"]),
            f"{r['return']:.2f}",
            str(r["recalls"]),
            f"{r['subgoals_reached']}/{r['subgoals_issued']}",
            f"{speed:.3f}",
        )
    return table


def states(layout: Layout, ep: EpisodeLog) -> list[State]:
    """The core state before each step of the episode and after the last, rebuilt from the log."""
    board = layout.board
    n_items = len(ep.item_cells)
    cells = np.asarray(ep.item_cells, np.int64)[None]
    cell_item = np.full((1, board.num_cells), -1, np.int64)
    cell_item[0, cells[0]] = np.arange(n_items)
    values = np.zeros((1, NUM_TYPES))
    values[0, : len(ep.hidden_values)] = ep.hidden_values
    present = np.ones((1, n_items), bool)
    known = np.zeros((1, NUM_TYPES), bool)
    slots = np.zeros(1, SLOT_DTYPE)
    slots[0] = (ep.meta.get("map_seed") or 0, ep.start_cell, ep.start_cell, 0, 0, 0.0, False)

    def snapshot() -> State:
        return State(
            layout=layout,
            move=board.move,
            slots=slots.copy(),
            item_cells=cells.copy(),
            item_types=np.asarray(ep.item_types, np.int64)[None].copy(),
            cell_item=cell_item,
            present=present.copy(),
            known=known.copy(),
            values=values,
            history=np.zeros((1, NUM_TYPES, 0)),
        )

    out = [snapshot()]
    for k, a in enumerate(ep.actions):
        p = ep.picked[k]
        if a == RECALL:
            present[:] = True
            slots["recalls"] += 1
        elif p >= 0:
            present[0, p] = False
            known[0, ep.item_types[p]] = True
        slots["pos"] = ep.positions[k]
        slots["steps"] = k + 1
        slots["inventory"] = ep.inventory[k]
        out.append(snapshot())
    return out


def replay(
    layout: Layout,
    ep: EpisodeLog,
    delay: float = 0.1,
    out: TextIO | None = None,
    color: bool | None = None,
) -> int:
    """Play the episode in the terminal as ANSI frames; returns the number of frames."""
    out = out or sys.stdout
    tty = out.isatty() if hasattr(out, "isatty") else False
    color = tty if color is None else color
    frames = states(layout, ep)
    for k, s in enumerate(frames):
        if tty and k:
            out.write("\x1b[H\x1b[2J")
        head = f"step {k}/{len(ep.actions)}"
        if k < len(ep.actions):
            head += f"  next action {ep.actions[k]}  subgoal {ep.subgoals[k]}"
        out.write(head + "\n" + render_ansi(s, 0, color=color) + "\n")
        out.flush()
        if delay > 0 and k + 1 < len(frames):
            time.sleep(delay)
    return len(frames)


def draw_png(layout: Layout, ep: EpisodeLog, path: str | Path, title: str = "") -> Path:
    """The trajectory as a figure in the style of the paper's Figure 3: one arrow colour per
    subgoal leg, each leg drawn a little off the cell centres (by leg, so that a way out and
    the way back along the same cells show side by side), a recall as a ring at the start (the
    agent jumps back). The legend gives each item type's colour and value (and the step that
    revealed it), the start, the recall ring and the legs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    from benchmark.constants import ITEM_TYPES
    from benchmark.recording.schema import known_from

    board = layout.board
    fig, ax = plt.subplots(figsize=(board.cols * 0.42 + 4, board.rows * 0.42 + 1))
    ax.imshow(board.walls, cmap="Greys", vmin=0, vmax=1.6, origin="upper")
    for i, cell in enumerate(ep.item_cells):
        r, c = divmod(int(cell), board.cols)
        rgb = TYPE_COLORS[int(ep.item_types[i])] / 255
        ax.add_patch(Rectangle((c - 0.32, r - 0.32), 0.64, 0.64, color=rgb, zorder=2))
    sr, sc = divmod(int(ep.start_cell), board.cols)
    ax.plot(sc, sr, marker="s", ms=11, mfc="none", mec="tab:blue", mew=2, zorder=3)

    cmap = plt.get_cmap("tab10")
    leg, goal = -1, None
    legs: dict[int, int] = {}  # leg -> its subgoal
    prev = int(ep.start_cell)
    for k, a in enumerate(ep.actions):
        g = ep.subgoals[k]
        if g != goal:
            goal, leg = g, leg + 1
            legs[leg] = g
        cur = int(ep.positions[k])
        if a == RECALL:
            ax.plot(sc, sr, marker="o", ms=16, mfc="none", mec="black", mew=1.5, zorder=4)
        elif cur != prev:
            (r0, c0), (r1, c1) = divmod(prev, board.cols), divmod(cur, board.cols)
            off = ((leg % 5) - 2) * 0.09  # each leg on its own lane, across the move
            dx, dy = (0.0, off) if r0 == r1 else (off, 0.0)
            ax.annotate(
                "",
                xy=(c1 + dx, r1 + dy),
                xytext=(c0 + dx, r0 + dy),
                arrowprops={
                    "arrowstyle": "-|>",
                    "color": cmap(leg % 10),
                    "lw": 1.8,
                    "mutation_scale": 10,
                    "shrinkA": 0,
                    "shrinkB": 0,
                },
                zorder=5,
            )
        prev = cur
    ax.set_xticks([])
    ax.set_yticks([])

    known = known_from(ep, NUM_TYPES)
    handles: list[Any] = []
    for t in sorted({int(t) for t in ep.item_types}):
        value = float(ep.hidden_values[t]) if t < len(ep.hidden_values) else float("nan")
        when = (
            f"revealed at step {known[t] - 1}" if known[t] <= len(ep.actions) else "never revealed"
        )
        handles.append(
            Patch(color=TYPE_COLORS[t] / 255, label=f"{ITEM_TYPES[t]} = {value:.3g} ({when})")
        )
    handles.append(
        Line2D([], [], marker="s", ms=9, mfc="none", mec="tab:blue", mew=2, ls="", label="start")
    )
    if RECALL in ep.actions:
        handles.append(
            Line2D(
                [], [], marker="o", ms=12, mfc="none", mec="black", mew=1.5, ls="", label="recall"
            )
        )
    for j, g in list(legs.items())[:10]:
        handles.append(
            Line2D([], [], color=cmap(j % 10), lw=2, label=f"leg {j}: {subgoal_name(g)}")
        )
    if len(legs) > 10:
        handles.append(Line2D([], [], color="none", label=f"... {len(legs) - 10} more legs"))
    ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        fontsize=8,
        frameon=False,
        borderaxespad=0,
    )
    rec = ep.record()
    ax.set_title(
        title
        or f"map {rec['map_index']} seed {rec['map_seed']}: {rec['steps']} steps, "
        f"{'success' if rec['success'] else 'failure'}, {rec['recalls']} recalls"
    )
    path = Path(path)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def subgoal_name(g: int) -> str:
    """A subgoal code as text."""
    return {SUBGOAL_NONE: "none", SUBGOAL_RECALL: "recall"}.get(g, f"item {g}")


BIND = "127.0.0.1"  # the viewer's servers listen on this machine only
WEB_PORT = 9090  # rerun's defaults
GRPC_PORT = 9876


def has_display() -> bool:
    """Whether a native viewer window can open (on Linux and the BSDs: an X or Wayland display)."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(
    path: str | Path,
    web: bool = False,
    web_port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
) -> list[str]:
    """The ``rerun`` command line that views a recording (the ``.rrd`` of the run if there is
    one), its servers bound to 127.0.0.1. ``web``: serve the web viewer over HTTP on
    ``web_port`` (open ``http://127.0.0.1:<web_port>``), no window needed."""
    p = Path(path)
    if p.suffix == ".mcap":
        rrd = p.with_suffix(".rrd")
        p = rrd if rrd.exists() else p  # the viewer also reads .mcap directly
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    argv = [exe, "--bind", BIND, "--port", str(grpc_port)]
    if web:
        argv += ["--serve-web", "--web-viewer-port", str(web_port)]
    return [*argv, str(p)]


def view(
    path: str | Path,
    web: bool | None = None,
    web_port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
) -> int:
    """Open a recording in the Rerun viewer: a native window, or with ``web`` (the default where
    there is no display) the web viewer served on 127.0.0.1 until interrupted."""
    if web is None:
        web = not has_display()
        if web:
            print(
                f"no display: serving the web viewer at http://{BIND}:{web_port} "
                "(Ctrl-C to stop; from another machine: ssh -L "
                f"{web_port}:{BIND}:{web_port} -L {grpc_port}:{BIND}:{grpc_port})",
                file=sys.stderr,
            )
    return run_viewer(viewer_command(path, web, web_port, grpc_port))


def run_viewer(argv: list[str]) -> int:
    """Run the viewer until it exits; its exit code. The viewer (a Python launcher and Rerun's
    own binary) runs in a session of its own, ended whole when this process is interrupted
    (Ctrl-C) or terminated, so that no port stays taken."""
    proc = subprocess.Popen(argv, start_new_session=True)

    def terminated(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, terminated)
    try:
        return proc.wait()
    finally:
        signal.signal(signal.SIGTERM, before)
        for sig in (signal.SIGTERM, signal.SIGKILL):  # the whole session, its binary included
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, sig)
            try:
                proc.wait(3.0)
                break
            except subprocess.TimeoutExpired:
                continue


__all__ = [
    "draw_png",
    "episode_table",
    "mcap_path",
    "replay",
    "states",
    "subgoal_name",
    "view",
    "viewer_command",
]
