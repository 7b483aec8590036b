"""The packages depend on each other one way only (README, Layout)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("handmodel", "identify", "fitting", "viewer", "capture", "synth", "dotglove")
# What each package may import from the project.
ALLOWED = {
    "handmodel": set(),
    "identify": set(),  # stands alone: it knows model graphs, not hands
    "fitting": {"handmodel"},
    "viewer": {"handmodel"},
    "capture": set(),  # what real cameras produce: nothing of ours
    "synth": {"handmodel", "capture"},  # renders into capture; the truth must not know the method
    "dotglove": set(PACKAGES),
}


def project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_dependencies_run_one_way(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        used = project_imports(path) - {package}
        assert used <= ALLOWED[package], f"{path.relative_to(ROOT)} imports {used}"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(path: Path, package: str) -> set[str]:
    """Project modules a module imports when it is loaded (not inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    me = _module_name(path)
    here = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: set[str] = set()
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = here.split(".")[: len(here.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            out |= {base} | {f"{base}.{a.name}" for a in node.names}
        elif isinstance(node, ast.If | ast.Try):  # TYPE_CHECKING blocks count too
            stack += node.body + node.orelse + getattr(node, "handlers", [])
        elif isinstance(node, ast.ExceptHandler):
            stack += node.body
    return {m for m in out if m.split(".")[0] in PACKAGES} - {me}


def test_no_import_cycles():
    modules = {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}
    graph = {
        m: {d for d in _top_level_imports(p, m.split(".")[0]) if d in modules}
        for m, p in modules.items()
    }
    # A package's __init__ importing its own modules is how packages are made; a cycle is
    # two modules that need each other.
    for m, deps in graph.items():
        deps -= {d for d in deps if m.startswith(d + ".") and modules[d].name == "__init__.py"}
    state: dict[str, int] = {}

    def visit(m: str, trail: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = [*trail[trail.index(d) :], d] if d in trail else [m, d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d, [*trail, d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


MAX_LINES = 600


@pytest.mark.parametrize("package", PACKAGES)
def test_long_files_say_why(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if text.count("\n") > MAX_LINES:
            doc = ast.get_docstring(ast.parse(text)) or ""
            assert "Why one file" in doc, (
                f"{path.relative_to(ROOT)} has {text.count(chr(10))} lines and no "
                "'Why one file' paragraph in its docstring"
            )


# The real path (a user's recordings, calibration, live cameras) must not need the
# renderer: run it in a fresh interpreter where importing synth or moderngl fails.
_NO_RENDERER = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("synth", "moderngl"):
            raise ImportError(f"{name} is blocked in this test")
sys.meta_path.insert(0, Block())
import capture, dotglove.cli
code = dotglove.cli.main(sys.argv[1:]) if len(sys.argv) > 1 else 0
assert "synth" not in sys.modules and "moderngl" not in sys.modules
sys.exit(code)
"""


def _without_renderer(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _NO_RENDERER, *argv],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )


def test_capture_and_the_cli_import_without_the_renderer():
    done = _without_renderer()
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
def test_track_calibrate_and_live_run_without_the_renderer(tmp_path):
    from capture import read_take, write_take
    from synth import record_to
    from synth.chessboard import Chessboard, board_poses, render_pairs

    take = record_to(tmp_path / "take", "pinch", 4, progress=False)
    done = _without_renderer("track", str(take), "--out", str(tmp_path / "out"), "-q")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out" / "poses.jsonl").exists()

    videos = tmp_path / "videos"
    t = read_take(take)
    write_take(videos, t.iter_frames(), t.rig, t.fps, layout="video")
    done = _without_renderer(
        "track", "--live", "--camera", str(videos / "left.mp4"), str(videos / "right.mp4"),
        "--rig", str(videos / "rig.yaml"), "--out", str(tmp_path / "live"),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr

    board = Chessboard(9, 6, 0.025)
    rng = np.random.default_rng(0)
    pairs = render_pairs(t.rig, board, board_poses(t.rig, board, 12, rng), rng)
    for side in ("left", "right"):
        (tmp_path / "boards" / side).mkdir(parents=True)
    for i, (left, right) in enumerate(pairs):
        cv2.imwrite(str(tmp_path / "boards" / "left" / f"{i:02d}.png"), left)
        cv2.imwrite(str(tmp_path / "boards" / "right" / f"{i:02d}.png"), right)
    done = _without_renderer(
        "calibrate", str(tmp_path / "boards"), "--board", "9x6", "--square-mm", "25",
        "--out", str(tmp_path / "rig.yaml"),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "rig.yaml").exists()


def test_every_package_is_installed():
    import tomllib

    doc = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    include = doc["tool"]["setuptools"]["packages"]["find"]["include"]
    assert {p.rstrip("*") for p in include} >= set(PACKAGES)
