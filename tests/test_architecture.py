"""The house: one folder per stage, arrows that only run down the data path, short modules that
say their job, and a core that installs and scores without the torch baselines."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
# The data path, first stage first: a module may import its own stage and earlier ones only.
# (constants and the executor are vocabulary and plumbing, below every stage.)
STAGES = {
    "constants": 0,
    "executor": 0,
    "maps": 1,
    "core": 2,
    "envs": 3,
    "experts": 4,
    "policies": 5,
    "recording": 6,
    "datasets": 6,
    "scoring": 7,
    "leaderboard": 8,
    "cli": 9,
}
MAX_LINES = 500


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of its code (lazy imports included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return found


def stage_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "benchmark" and parts[1] in STAGES else None


def test_layout__every_benchmark_module_is_in_a_stage_folder():
    top = {p.name for p in (ROOT / "benchmark").glob("*.py")}
    assert top == {"__init__.py", "constants.py"}
    folders = {p.name for p in (ROOT / "benchmark").iterdir() if (p / "__init__.py").exists()}
    assert folders == set(STAGES) - {"constants"}


@pytest.mark.parametrize("path", modules("benchmark"), ids=lambda p: str(p.relative_to(ROOT)))
def test_layout__imports_run_down_the_data_path_only(path: Path):
    rel = path.relative_to(ROOT / "benchmark")
    mine = STAGES.get(rel.parts[0].removesuffix(".py")) if len(rel.parts) > 1 else None
    for module in imports(path):
        assert not module.startswith("baselines"), f"{rel} imports {module}: the core never may"
        other = stage_of(module)
        if mine is None or other is None:
            continue
        assert STAGES[other] <= mine, f"{rel} (stage {mine}) imports {module} (stage {other})"
        if STAGES[other] == mine and other != rel.parts[0]:
            pytest.fail(f"{rel} imports {module}: stages of the same rank stay apart")


@pytest.mark.parametrize(
    "path", modules("benchmark") + modules("baselines"), ids=lambda p: str(p.relative_to(ROOT))
)
def test_layout__each_module_is_short_and_states_its_job(path: Path):
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_LINES + 100, f"{path.name}: split it"
    if path.name != "__main__.py":
        doc = ast.get_docstring(ast.parse(text))
        assert doc and len(doc.splitlines()[0]) > 10, f"{path}: no first line saying its job"


def test_layout__no_import_circles_between_baselines_modules():
    graph = {
        p.stem: {m.split(".")[1] for m in imports(p) if m.startswith("baselines.")}
        for p in modules("baselines")
    }
    for start in graph:
        seen, todo = set(), list(graph[start])
        while todo:
            m = todo.pop()
            assert m != start, f"baselines.{start} imports itself back through {sorted(seen)}"
            if m not in seen and m in graph:
                seen.add(m)
                todo.extend(graph[m])


@pytest.mark.parametrize("package", sorted(set(STAGES) - {"constants"}))
def test_layout__each_package_lists_its_public_names(package: str):
    mod = importlib.import_module(f"benchmark.{package}")
    assert mod.__all__, package
    for name in mod.__all__:
        assert hasattr(mod, name), f"benchmark.{package}.__all__ names {name!r}, which is missing"


def test_architectures__checkpoints_are_found_through_entry_points():
    from benchmark.policies import architectures

    found = architectures()
    assert {"baselines.hdqn", "baselines.rl2"} <= set(found)
    assert all(ep.value.startswith("baselines.") for ep in found.values())


def test_core__scores_without_torch_or_baselines(tmp_path: Path):
    """With torch and baselines unimportable, the core scores a built-in, and a checkpoint is
    refused with the extra to install named."""
    import subprocess
    import sys

    code = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "baselines"):
            raise ImportError(f"{{name}} is blocked for this test")
sys.meta_path.insert(0, Block())
from benchmark.policies import SubmissionError, load_policy
from benchmark.maps import load_layout
from benchmark import score
doc = score("greedy", "cross", episodes=2, workers=1, record=False, quiet=True)
assert doc["layouts"]["cross"]["success_rate"] == 1.0, doc
try:
    load_policy({str(ROOT / "checkpoints" / "cross" / "cql" / "seed0")!r}, load_layout("cross"))
except SubmissionError as e:
    assert "recallgrid[baselines]" in str(e), e
else:
    raise AssertionError("a checkpoint loaded without its architecture's package")
assert "torch" not in sys.modules and "baselines" not in sys.modules
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_policy_side__imports_no_compiled_core_scorer_or_recording(tmp_path: Path):
    """A policy's process (the worker, a submission loaded from a file, the wire format) loads
    neither numba, the scorer, the recorders, nor pyarrow: a trivial policy starts in the time
    of numpy and gymnasium."""
    import subprocess
    import sys

    policy = tmp_path / "trivial.py"
    policy.write_text(
        "class P:\n"
        "    def __init__(self, layout):\n        pass\n"
        "    def reset(self, obs):\n        pass\n"
        "    def act(self, obs):\n        return 0\n"
    )
    code = f"""
import sys
import benchmark.policies.worker
from benchmark.maps import load_layout
from benchmark.policies.submission import load_policy
from benchmark.core.interface import record_dtype, check_action
load_policy({str(policy) + ":P"!r}, load_layout("cross")).act(None)
record_dtype(load_layout("cross"))
heavy = [m for m in sys.modules if m.split(".")[0] in ("numba", "pyarrow", "torch")
         or m.startswith(("benchmark.scoring", "benchmark.recording", "benchmark.datasets"))]
print(heavy)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.strip() == "[]", (out.stdout, out.stderr[-2000:])


def test_interface__record_matches_the_observation_space():
    """The numba-free record layout has the keys, dtypes and shapes of the gymnasium space."""
    from benchmark.core.interface import OBS_KEYS, observation_fields
    from benchmark.core.observation import observation_space
    from benchmark.maps import LAYOUT_NAMES, load_layout

    for name in LAYOUT_NAMES:
        layout = load_layout(name)
        space = observation_space(layout)
        assert set(space.spaces) == set(OBS_KEYS)
        fields = observation_fields(layout)
        for k in OBS_KEYS:
            assert fields[k] == (np.dtype(space[k].dtype), space[k].shape), (name, k)
