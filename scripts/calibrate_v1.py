"""Calibrate the -v1 value distributions to the paper's own greedy figures (issue #17).

The paper reports, per layout, the greedy expert's rewards per episode and speed with respect to
optimal on its 160 evaluation maps (``benchmark/data/reference/paper_tables.csv``, from the
paper's Tables 1-4); it does not publish its value parameters. Greedy's speed depends mostly on
how spread out the item values are, so this script searches the value parameters of each layout
(the level range ``U(low, high)`` and one factor on every volatility: the sigmas of the four
processes and the jump sizes' sigma) and, for Maze, also the fixed places of its ten items.

For each candidate it plays greedy on ``--fit`` training maps (seeds 0, 1, ...) and on the
160 maps of the layout's -v1 evaluation set (its own seed stream,
:func:`benchmark.scoring.evalsets.eval_seeds`), with the optimal expert's lengths, under the
-v1 rules (the goal step pays +10 alone). A candidate fits when
both of greedy's figures on the evaluation maps fall inside the paper's figures' sampling error:
``|ours - paper| <= 1.96 * sd / sqrt(160)``, ``sd`` the per-map spread of our own figures. Of
the fitting candidates the one closest to the paper on the training maps (the expectation) is
chosen; where none fits, the closest is reported with its distance, as such.

    python scripts/calibrate_v1.py [--layouts maze cross ...] [--fit 3000] [--json OUT]

Everything is seeded: the same command prints the same table on any machine.
"""

from __future__ import annotations

import argparse
import csv
import importlib.resources
import itertools
import json
import re
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmark import shipped_folder
from benchmark.experts.optimal import optimal_plans
from benchmark.experts.rollout import greedy_batch, run_batch
from benchmark.maps.generator import generate_maps
from benchmark.maps.layouts import LAYOUT_NAMES, Layout, parse_layout
from benchmark.scoring.evalsets import EVAL_MAPS, eval_seeds

Z = 1.96  # two-sided 95%
SIGMAS = (
    "pure_normal.sigma",
    "progressive_normal.sigma",
    "gbm.sigma",
    "merton.sigma",
    "merton.jump_sigma",
)


def paper_greedy() -> dict[str, tuple[float, float]]:
    """(speed wrt optimal, rewards per episode) of the paper's greedy expert, per layout."""
    path = importlib.resources.files("benchmark") / "data" / "reference" / "paper_tables.csv"
    rows = csv.DictReader(path.read_text().splitlines())
    return {
        r["layout"]: (float(r["speed_wrt_optimal"]), float(r["rewards_per_episode"]))
        for r in rows
        if r["method"] == "Greedy"
    }


@dataclass(frozen=True)
class Candidate:
    level: tuple[float, float]
    scale: float  # on every sigma of the processes
    placement: int = 0  # Maze: 0 the -v0 places of the items, k > 0 the k-th drawn placement

    def describe(self) -> str:
        where = "" if not self.placement else f", item places #{self.placement}"
        return f"level U({self.level[0]:g}, {self.level[1]:g}), sigmas x {self.scale:g}{where}"


def layout_text(base: str, c: Candidate) -> str:
    """The -v0 layout file ``base`` with the candidate's parameters (and version 1)."""

    def sub(text: str, key: str, value: str) -> str:
        return re.sub(rf"^{re.escape(key)}: .*$", f"{key}: {value}", text, count=1, flags=re.M)

    text = sub(base, "version", "1")
    text = sub(text, "level", f"{c.level[0]:g} {c.level[1]:g}")
    for key in SIGMAS:
        found = re.search(rf"^{re.escape(key)}: (.*)$", text, flags=re.M)
        if found:
            text = sub(text, key, f"{float(found.group(1)) * c.scale:g}")
    return place_items(text, c.placement) if c.placement else text


def place_items(text: str, k: int) -> str:
    """The same items (types and count) on the k-th set of fixed free cells drawn (seeded)."""
    head, grid = text.split("grid:\n")
    rows = [list(r) for r in grid.rstrip("\n").split("\n")]
    items = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch in "abchg"]
    types = [rows[r][c] for r, c in items]
    for r, c in items:
        rows[r][c] = "."
    free = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "."]
    rng = np.random.Generator(np.random.PCG64(k))
    for (r, c), ch in zip(
        [free[i] for i in rng.choice(len(free), len(types), replace=False)], types, strict=True
    ):
        rows[r][c] = ch
    return head + "grid:\n" + "\n".join("".join(r) for r in rows) + "\n"


def greedy_figures(layout: Layout, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Per map: greedy's speed wrt optimal and its return (under the layout's version's rules:
    from -v1 on the goal step pays +10 alone)."""
    maps = generate_maps(layout, seeds)
    run = run_batch(layout, maps, greedy_batch)
    optimal = optimal_plans(layout, maps).lengths
    speed = np.where(run.success, optimal / np.maximum(run.lengths, 1), 0.0)
    return speed, run.returns


@dataclass
class Result:
    candidate: Candidate
    fit: tuple[float, float]  # (speed, reward) on the training maps
    eval: tuple[float, float]  # on the 160 evaluation maps
    tolerance: tuple[float, float]  # Z * sd / sqrt(160) on the evaluation maps
    distance: float  # on the training maps, in units of the tolerance (max of the two)
    fits: bool  # both evaluation figures inside the tolerance
    others: tuple[float, float] | None = None  # unbalanced: range of the non-jackpot values


def evaluate(base: str, c: Candidate, paper: tuple[float, float], fit: list[int], layout: str):
    lay = parse_layout(layout_text(base, c), source=f"<{layout} {c.describe()}>")
    s_fit, r_fit = greedy_figures(lay, fit)
    seeds = eval_seeds(lay)
    s_ev, r_ev = greedy_figures(lay, seeds)
    tol = (Z * s_ev.std() / np.sqrt(EVAL_MAPS), Z * r_ev.std() / np.sqrt(EVAL_MAPS))
    fit_mean = (float(s_fit.mean()), float(r_fit.mean()))
    ev_mean = (float(s_ev.mean()), float(r_ev.mean()))
    dist = max(abs(fit_mean[i] - paper[i]) / max(tol[i], 1e-9) for i in (0, 1))
    fits = all(abs(ev_mean[i] - paper[i]) <= tol[i] for i in (0, 1))
    others = None
    if lay.value_scheme == "unbalanced":
        values = np.stack([m.values for m in generate_maps(lay, seeds)])  # (maps, types)
        present = np.unique(lay.board.item_types)
        v = values[:, present]
        jackpot = v.argmax(axis=1)
        rest = np.delete(v, [i * v.shape[1] + j for i, j in enumerate(jackpot)])
        others = (float(rest.min()), float(rest.max()))
    return Result(c, fit_mean, ev_mean, (float(tol[0]), float(tol[1])), dist, fits, others)


def grid(levels: Iterable[float], widths: Iterable[float], scales: Iterable[float], places=(0,)):
    for lo, w, sc, p in itertools.product(levels, widths, scales, places):
        yield Candidate((lo, lo + w), sc, p)


# Where each layout is searched: a coarse grid, then finer grids around the best so far.
SEARCH = {
    "cross": lambda: grid(range(20, 44, 3), (2, 4, 6, 8, 10), (0.1, 0.25, 0.5, 0.75)),
    "no_walls": lambda: grid(range(8, 22, 2), (2, 4, 6, 8), (0.05, 0.1, 0.25, 0.5)),
    "unbalanced_cross": lambda: grid((0, 0.5, 1, 2), (0.5, 1, 2, 4), (0.05, 0.1, 0.25)),
    # the item places first (at one value setting), then the values at the best places
    "maze": lambda: grid(range(10, 36, 5), (6,), (0.25,), range(0, 25)),
}


def values_around(best: Candidate) -> Iterator[Candidate]:
    """The coarse value grid at ``best``'s item places."""
    return grid(range(10, 46, 5), (2, 6, 12), (0.1, 0.25, 0.5), (best.placement,))


def refine(best: Candidate) -> Iterator[Candidate]:
    lo, hi = best.level
    w = hi - lo
    for dlo, dw, f in itertools.product((-1, -0.5, 0, 0.5, 1), (-1, 0, 1), (0.8, 1, 1.25)):
        if w + dw > 0 and lo + dlo >= 0:
            yield Candidate((lo + dlo, lo + dlo + w + dw), round(best.scale * f, 4), best.placement)


def calibrate(layout: str, fit_maps: int, quiet: bool = False) -> list[Result]:
    """Every candidate tried for ``layout``, best first (fitting ones, then by distance)."""
    base = _base(layout)
    paper = paper_greedy()[layout]
    fit = list(range(fit_maps))
    results: dict[Candidate, Result] = {}

    def run(cands: Iterable[Candidate]) -> None:
        for c in cands:
            if c in results:
                continue
            try:
                results[c] = evaluate(base, c, paper, fit, layout)
            except RuntimeError:  # values too low for the goal: no feasible map
                continue

    run(SEARCH[layout]())
    if layout == "maze":
        run(values_around(min(results.values(), key=_rank).candidate))
    run(refine(min(results.values(), key=_rank).candidate))
    ranked = sorted(results.values(), key=_rank)
    if not quiet:
        print(f"  {layout}: {len(results)} candidates")
    return ranked


def _base(layout: str) -> str:
    """The -v0 layout file's text."""
    return (shipped_folder("benchmark.layout_files", "layouts") / f"{layout}.txt").read_text()


def _rank(r: Result) -> tuple[bool, float, float]:
    """Fitting first; the unbalanced layout's "little to no value" as tight as it fits (its
    greedy depends only on where the jackpot is); then closest on the training maps."""
    spread = max(abs(r.others[0]), abs(r.others[1])) if r.others else 0.0
    return (not r.fits, spread, r.distance)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", nargs="+", default=list(LAYOUT_NAMES), choices=LAYOUT_NAMES)
    ap.add_argument("--fit", type=int, default=3000, help="training maps per candidate")
    ap.add_argument("--json", default=None, help="write the chosen parameters here")
    ap.add_argument(
        "--write-layouts", default=None, help="write each chosen -v1 layout file into this folder"
    )
    args = ap.parse_args(argv)
    paper = paper_greedy()
    t0 = time.perf_counter()
    chosen: dict[str, dict] = {}
    rows = []
    for layout in args.layouts:
        best = calibrate(layout, args.fit)[0]
        rows.append((layout, best))
        if args.write_layouts:
            out = Path(args.write_layouts) / f"{layout}.txt"
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(layout_text(_base(layout), best.candidate))
        chosen[layout] = {
            "level": list(best.candidate.level),
            "sigma_scale": best.candidate.scale,
            "placement": best.candidate.placement,
            "fits": best.fits,
            "paper": dict(zip(("speed", "reward"), paper[layout], strict=True)),
            "ours_eval": dict(zip(("speed", "reward"), best.eval, strict=True)),
            "ours_fit": dict(zip(("speed", "reward"), best.fit, strict=True)),
            "tolerance": dict(zip(("speed", "reward"), best.tolerance, strict=True)),
            "others_range": best.others,
        }
    secs = time.perf_counter() - t0
    print(f"\ngreedy on the 160 -v1 evaluation maps against the paper ({secs:.0f} s)")
    print(
        f"{'layout':>17} {'paper speed':>12} {'ours':>14} {'paper reward':>13} {'ours':>15}"
        "  fits  parameters"
    )
    for layout, r in rows:
        p = paper[layout]
        print(
            f"{layout:>17} {p[0]:12.3f} {r.eval[0]:7.3f}±{r.tolerance[0]:.3f} {p[1]:13.2f} "
            f"{r.eval[1]:8.2f}±{r.tolerance[1]:.2f}  {'yes' if r.fits else 'NO ':>4}  "
            f"{r.candidate.describe()}"
            + (f"; others {r.others[0]:.2f} to {r.others[1]:.2f}" if r.others else "")
        )
        print(
            f"{'':>17} {'':>12} {r.fit[0]:7.3f} {'':>6} {'':>13} {r.fit[1]:8.2f}"
            f"        on {args.fit:,} training maps"
            + ("" if r.fits else f"; closest, {r.distance:.2f} tolerances away")
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(chosen, f, indent=2, sort_keys=True)
            f.write("\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
