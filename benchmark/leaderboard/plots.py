"""The leaderboard's plots: success rate and speed per method and layout, beside the paper's."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from benchmark.leaderboard.page import TITLES, paper_rows
from benchmark.leaderboard.scores import seed_stats


def plot(scores: list[dict[str, Any]], layout: str, path: Path) -> None:
    """A bar chart of success rate and speed per method, ours beside the paper's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, success, speed, colors = [], [], [], []
    for doc in scores:
        s = doc["layouts"].get(layout)
        runs = doc.get("seeds", {}).get(layout)
        if runs:
            names.append(doc["method"])
            success.append(seed_stats(runs, "success_rate")[0])  # type: ignore[index]
            speed.append(seed_stats(runs, "speed_wrt_optimal")[0])  # type: ignore[index]
            colors.append("tab:green")
        elif s:
            names.append(doc["method"])
            success.append(s["success_rate"])
            speed.append(s["speed_wrt_optimal"])
            colors.append("tab:blue")
    for row in paper_rows():
        if row["layout"] == layout:
            names.append(f"{row['method']} (paper)")
            success.append(float(row["success_rate"] or 0))
            speed.append(float(row["speed_wrt_optimal"] or 0))
            colors.append("tab:gray")
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.35 * len(names) + 1.5), sharey=True)
    for ax, vals, title in zip(
        axes, (success, speed), ("Success rate", "Speed wrt. optimal"), strict=True
    ):
        ax.barh(range(len(names)), vals, color=colors)
        ax.set_title(title)
        ax.set_xlim(0, 1.05)
        ax.invert_yaxis()
    axes[0].set_yticks(range(len(names)), names)
    fig.suptitle(
        f"RecallGrid — {TITLES[layout]} (blue: references, green: trained baselines, "
        "mean over seeds; grey: the paper)"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
