"""The leaderboard takes only full, current, sandboxed runs, and its plots show their uncertainty.

Each refusal is checked on a small crafted score folder: a real greedy run on all four layouts,
edited in one field, must make ``recallgrid leaderboard`` exit 2 with one line naming the file
and the reason, and write nothing."""

from __future__ import annotations

import copy
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from benchmark.cli import main
from benchmark.leaderboard import load_scores
from benchmark.leaderboard.plots import figure, plot_rows
from benchmark.scoring import score

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "leaderboard" / "scores"


@pytest.fixture(scope="module")
def greedy() -> dict[str, Any]:
    """A valid top-level score file: greedy on the four layouts' full public sets."""
    return score("greedy", "all", workers=1, record=False, quiet=True)


@pytest.fixture
def folder(tmp_path, greedy) -> Path:
    """A valid score folder: greedy.json, its fresh-set run, one baseline seed."""
    scores = tmp_path / "scores"
    (scores / "fresh").mkdir(parents=True)
    (scores / "greedy.json").write_text(json.dumps(greedy))
    shutil.copy(COMMITTED / "fresh" / "greedy.json", scores / "fresh" / "greedy.json")
    seed = copy.deepcopy(greedy) | {"method": "Greedy-as-baseline", "seed": 0}
    seed["layouts"] = {"cross": seed["layouts"]["cross"]}
    (scores / "baselines" / "greedy").mkdir(parents=True)
    (scores / "baselines" / "greedy" / "cross-seed0.json").write_text(json.dumps(seed))
    return scores


def leaderboard(scores: Path, capsys, *extra: str) -> tuple[int, str]:
    argv = ["leaderboard", "--scores", str(scores), "--output", str(scores.parent / "L.md")]
    try:
        code = main([*argv, *extra])
    except SystemExit as e:  # an argument the parser refuses
        code = int(e.code or 0)
    return code, capsys.readouterr().err


def edit(path: Path, change: Callable[[dict[str, Any]], None]) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def test_leaderboard__a_valid_folder_is_rendered(folder, capsys):
    code, err = leaderboard(folder, capsys, "--no-plots")
    assert (code, err) == (0, "")
    page = (folder.parent / "L.md").read_text()
    assert "| greedy | 1.000" in page
    assert "Greedy-as-baseline (1 seeds)" in page


REFUSALS = {
    # name: (the file edited, relative to the folder; the edit; words the message must hold)
    "fewer than 160 maps": (
        "greedy.json",
        lambda d: d["layouts"]["cross"].update(episodes=40),
        ["layouts.cross", "40 maps", "160"],
    ),
    "a layout missing": (
        "greedy.json",
        lambda d: d["layouts"].pop("maze"),
        ["lacks the layouts maze"],
    ),
    "the issue's file: one layout of 40 maps": (
        "greedy.json",
        lambda d: d.update(layouts={"cross": d["layouts"]["cross"] | {"episodes": 40}}),
        ["lacks the layouts"],
    ),
    "another evaluation set's checksum": (
        "greedy.json",
        lambda d: d["layouts"]["no_walls"].update(evalset_sha256="0" * 64),
        ["layouts.no_walls", "checksum", "re-score"],
    ),
    "an unknown layout": (
        "greedy.json",
        lambda d: d["layouts"].update(moon=d["layouts"]["cross"]),
        ["unknown layout 'moon'"],
    ),
    "scored without the sandbox": (
        "greedy.json",
        lambda d: d["isolation"].update(sandbox=False),
        ["without the sandbox"],
    ),
    "no isolation record": (
        "greedy.json",
        lambda d: d.pop("isolation"),
        ["no 'isolation' record"],
    ),
    "another recallgrid version": (
        "greedy.json",
        lambda d: d["versions"].update(recallgrid="0.0.1"),
        ["recallgrid 0.0.1", "not the current"],
    ),
    "a privileged claim that escapes the sandbox": (
        "greedy.json",
        lambda d: d.update(privileged=True, isolation={"sandbox": False}),
        ["privileged", "'greedy'"],
    ),
    "a fresh-set run among the public ones": (
        "greedy.json",
        lambda d: d.update(evalset={"kind": "fresh"}),
        ["evalset.kind", "'public'"],
    ),
    "a fresh set whose secret is not the committed one": (
        "fresh/greedy.json",
        lambda d: d["evalset"].update(secret="12345"),
        ["does not hash to evalset.commitment"],
    ),
    "a fresh set scored on fewer maps": (
        "fresh/greedy.json",
        lambda d: d["layouts"]["maze"].update(episodes=159),
        ["layouts.maze", "159 maps"],
    ),
    "a fresh set without the sandbox": (
        "fresh/greedy.json",
        lambda d: d["isolation"].update(sandbox=False),
        ["without the sandbox"],
    ),
    "a baseline seed of fewer maps": (
        "baselines/greedy/cross-seed0.json",
        lambda d: d["layouts"]["cross"].update(episodes=1),
        ["layouts.cross", "1 maps"],
    ),
    "a baseline seed of another layout than its name's": (
        "baselines/greedy/cross-seed0.json",
        lambda d: d.update(layouts={"maze": d["layouts"]["cross"]}),
        ["not cross only"],
    ),
    "a baseline seed with an old checksum": (
        "baselines/greedy/cross-seed0.json",
        lambda d: d["layouts"]["cross"].update(evalset_sha256="f" * 64),
        ["checksum"],
    ),
    "a baseline seed of an older version": (
        "baselines/greedy/cross-seed0.json",
        lambda d: d.pop("versions"),
        ["recallgrid None"],
    ),
    "layouts of two versions in one file": (
        "greedy.json",
        lambda d: d["layouts"].update({"cross-v1": d["layouts"]["cross"]}),
        ["several versions"],
    ),
    "a -v1 baseline seed in the -v0 folder": (
        "baselines/greedy/cross-seed0.json",
        lambda d: d.update(layouts={"cross-v1": d["layouts"]["cross"]}),
        ["not cross only"],
    ),
}


@pytest.mark.parametrize(("name", "change", "words"), REFUSALS.values(), ids=list(REFUSALS))
def test_leaderboard__refuses_a_score_file_with_one_line_exit_2(
    folder, capsys, name, change, words
):
    edit(folder / name, change)
    code, err = leaderboard(folder, capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("recallgrid leaderboard: error: "), err
    assert str(folder / name) in err, err
    for word in words:
        assert word in err, (word, err)
    assert not (folder.parent / "L.md").exists()  # nothing is written
    assert not (folder.parent / "leaderboard").exists()


def test_leaderboard__refuses_a_fresh_run_without_its_submission(folder, capsys):
    (folder / "fresh" / "greedy.json").rename(folder / "fresh" / "other.json")
    code, err = leaderboard(folder, capsys, "--no-plots")
    assert code == 2 and "other.json" in err and "no public-set score file" in err


def test_leaderboard__an_empty_or_missing_folder_is_refused(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code, err = leaderboard(tmp_path / "empty", capsys)
    assert code == 2 and "no score files" in err and err.count("\n") == 1
    assert not (tmp_path / "L.md").exists()
    code, err = leaderboard(tmp_path / "missing", capsys)
    assert code == 2 and "--scores" in err and "missing" in err


@pytest.mark.parametrize("version", [0, 1])
def test_leaderboard__the_committed_score_files_validate(version):
    from benchmark.maps.layouts import version_layouts

    docs = load_scores(COMMITTED / "v1" if version else COMMITTED)
    names = [d["method"] for d in docs]
    assert {"greedy", "optimal", "random", "belief"} <= set(names)
    assert sum("seeds" in d for d in docs) == 9  # the trained baselines
    for d in docs:
        if "seeds" in d:
            assert set(d["seeds"]) == set(version_layouts(version)), d["method"]
            assert all(len(runs) == 3 for runs in d["seeds"].values()), d["method"]
        else:
            assert set(d["layouts"]) == set(version_layouts(version)), d["method"]
            assert "fresh" in d, d["method"]


def test_plots__one_bar_per_row_with_error_bars_and_a_legend():
    from matplotlib.collections import LineCollection
    from matplotlib.container import ErrorbarContainer

    scores = load_scores(COMMITTED)
    rows = plot_rows(scores, "maze")
    ours = [r for r in rows if r.kind != "paper"]
    assert len(ours) == len(scores)  # every score file and baseline has its row
    fig = figure(scores, "maze")
    try:
        for ax in fig.axes:
            bars = ax.containers[0]
            assert len(bars.patches) == len(rows)
            (errors,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
            (segments,) = [c for c in errors.lines[2] if isinstance(c, LineCollection)]
            assert len(segments.get_segments()) == len(ours)  # the paper reports no interval
            assert len(ax.texts) == len(rows)  # a value beside every bar, zero ones too
            privileged = [i for i, r in enumerate(rows) if r.kind == "privileged"]
            assert privileged and all(bars.patches[i].get_hatch() for i in privileged)
            assert not any(
                bars.patches[i].get_hatch() for i, r in enumerate(rows) if r.kind != "privileged"
            )
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any("privileged" in t for t in labels)
        assert any("seeds" in t for t in labels) and any("paper" in t for t in labels)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_plots__a_baselines_error_bar_is_the_seed_std():
    scores = load_scores(COMMITTED)
    (row,) = [r for r in plot_rows(scores, "cross") if r.label == "CQL (3 seeds)"]
    (doc,) = [d for d in scores if d["method"] == "CQL"]
    vals = [s["success_rate"] for s in doc["seeds"]["cross"]]
    mean = sum(vals) / 3
    std = (sum((v - mean) ** 2 for v in vals) / 3) ** 0.5
    assert row.values["success_rate"] == pytest.approx((mean, mean - std, mean + std))
