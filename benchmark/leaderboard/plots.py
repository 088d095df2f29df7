"""The leaderboard's plots: success rate and speed per method and layout, with their
uncertainty, beside the paper's reported figures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.leaderboard.page import paper_rows
from benchmark.leaderboard.page import title as layout_title
from benchmark.leaderboard.scores import seed_stats
from benchmark.maps.layouts import split_key

PANELS = (("success_rate", "Success rate"), ("speed_wrt_optimal", "Speed wrt. optimal"))
# kind -> (face colour, hatch, legend text)
STYLES = {
    "reference": ("tab:blue", "", "built-in reference (95% interval)"),
    "privileged": ("lightsteelblue", "///", "privileged reference: reads hidden values"),
    "submission": ("tab:orange", "", "submission (95% interval)"),
    "baseline": ("tab:green", "", "trained baseline (mean ± std over seeds)"),
    "paper": ("tab:gray", "", "the paper's figure (its own maps; no interval)"),
}


@dataclass(frozen=True)
class PlotRow:
    """One bar of each panel: a label, its kind (a key of ``STYLES``) and per panel metric the
    value with its interval ``(value, low, high)``; ``low``/``high`` None where there is none,
    ``value`` None where there is no figure."""

    label: str
    kind: str
    values: dict[str, tuple[float | None, float | None, float | None]]


def plot_rows(scores: list[dict[str, Any]], layout: str) -> list[PlotRow]:
    """The rows of a layout's plot, in the page's order: score files, baselines, the paper."""
    from benchmark.policies.submission import BUILTINS

    out = []
    for doc in scores:
        runs = doc.get("seeds", {}).get(layout)
        s = doc["layouts"].get(layout)
        values: dict[str, tuple[float | None, float | None, float | None]] = {}
        if runs:
            for key, _ in PANELS:
                st = seed_stats(runs, key)
                values[key] = (
                    (None, None, None) if st is None else (st[0], st[0] - st[1], st[0] + st[1])
                )
            out.append(PlotRow(f"{doc['method']} ({len(runs)} seeds)", "baseline", values))
        elif s:
            for key, _ in PANELS:
                ci = s.get(f"{key}_ci") or (None, None)
                values[key] = (s[key], ci[0], ci[1])
            if doc.get("privileged"):
                kind, label = "privileged", f"{doc['method']} (privileged)"
            else:
                kind = "reference" if doc.get("policy") in BUILTINS else "submission"
                label = doc["method"]
            out.append(PlotRow(label, kind, values))
    for row in paper_rows():
        if row["layout"] == split_key(layout)[0]:
            values = {key: (float(row[key]) if row[key] else None, None, None) for key, _ in PANELS}
            out.append(PlotRow(f"{row['method']} (paper)", "paper", values))
    return out


def figure(scores: list[dict[str, Any]], layout: str) -> Any:
    """The matplotlib figure of a layout: one horizontal bar per row in each panel, an error
    bar on every row that has an interval, the value written beside each bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    rows = plot_rows(scores, layout)
    ys = list(range(len(rows)))
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.32 * len(rows) + 2.6), sharey=True)
    for ax, (key, title) in zip(axes, PANELS, strict=True):
        vals = [r.values[key][0] for r in rows]
        ax.barh(
            ys,
            [v or 0.0 for v in vals],
            color=[STYLES[r.kind][0] for r in rows],
            hatch=[STYLES[r.kind][1] for r in rows],
            edgecolor="black",
            linewidth=0.4,
        )
        with_ci = [(i, r.values[key]) for i, r in enumerate(rows) if r.values[key][1] is not None]
        if with_ci:
            mid = [v or 0.0 for _, (v, _, _) in with_ci]
            ax.errorbar(
                mid,
                [i for i, _ in with_ci],
                xerr=[
                    [
                        max(m - (lo or 0.0), 0.0)
                        for m, (_, (_, lo, _)) in zip(mid, with_ci, strict=True)
                    ],
                    [
                        max((hi or 0.0) - m, 0.0)
                        for m, (_, (_, _, hi)) in zip(mid, with_ci, strict=True)
                    ],
                ],
                fmt="none",
                ecolor="black",
                elinewidth=1,
                capsize=3,
            )
        for i, r in enumerate(rows):
            v, _, high = r.values[key]
            x = max(v or 0.0, high or 0.0) + 0.015
            ax.text(x, i, "n/a" if v is None else f"{v:.2f}", va="center", fontsize=8)
        ax.set_title(title)
        ax.set_xlim(0, 1.2)
        ax.set_xticks([0, 0.25, 0.5, 0.75, 1.0])
        ax.grid(axis="x", alpha=0.3)
        ax.set_axisbelow(True)
    axes[0].set_yticks(ys, [r.label for r in rows])
    axes[0].invert_yaxis()
    kinds = [k for k in STYLES if any(r.kind == k for r in rows)]
    handles: list[Any] = [
        Patch(facecolor=STYLES[k][0], hatch=STYLES[k][1], edgecolor="black", label=STYLES[k][2])
        for k in kinds
    ]
    handles.append(Line2D([], [], color="black", marker="|", markersize=8, label="error bar"))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    version = split_key(layout)[1]
    fig.suptitle(f"RecallGrid — {layout_title(layout)}: 160 evaluation maps (-v{version})")
    fig.tight_layout(rect=(0, 0.6 / fig.get_figheight(), 1, 1))  # room for the legend
    return fig


def plot(scores: list[dict[str, Any]], layout: str, path: Path) -> None:
    """Write a layout's figure (see :func:`figure`) to ``path`` (PNG)."""
    import matplotlib.pyplot as plt

    fig = figure(scores, layout)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
