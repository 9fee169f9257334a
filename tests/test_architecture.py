"""The one-way dependencies of docs/architecture.md, checked on the source (ast, no imports run)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "benchtool"

#: layer -> layers it must never import
FORBIDDEN = {
    "model": {"sim", "devices", "plant", "procedures", "records", "analysis", "report", "cli"},
    "protocols": {"sim", "devices", "plant", "procedures", "records", "analysis", "report", "cli"},
    "sim": {"devices", "plant", "procedures", "records", "analysis", "report", "cli"},
    "analysis": {"devices", "plant", "procedures", "cli"},
    "report": {"devices", "plant", "procedures", "cli"},
    "records": {"devices", "plant", "procedures", "report", "cli"},
    "plant": {"devices", "procedures", "cli"},
    "devices": {"plant", "procedures", "cli"},
    "procedures": {"cli"},
    # what runs on a board: rendered from the contract and the model, never from the host or the plant
    "firmware": {"sim", "devices", "plant", "procedures", "records", "analysis", "report", "cli"},
}


def _imported_layers(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    layers = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "benchtool" and len(parts) > 1:
                layers.add(parts[1])
    return layers


def _sources():
    for layer in FORBIDDEN:
        for path in sorted((PKG / layer).rglob("*.py")):
            yield layer, path


@pytest.mark.parametrize("layer,path", list(_sources()), ids=lambda v: str(v).split("benchtool/")[-1])
def test_dependencies_point_one_way(layer, path):
    bad = _imported_layers(path) & FORBIDDEN[layer]
    assert not bad, f"{path.relative_to(PKG)} ({layer}) imports {sorted(bad)}"


def test_no_module_past_600_lines():
    long = [
        (str(p.relative_to(PKG)), n)
        for p in PKG.rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > 650
    ]
    assert not long, f"modules past ~600 lines: {long}"


def test_ruff_clean():
    """The code base stays ruff clean (configuration in pyproject.toml)."""
    import shutil
    import subprocess
    import sys

    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff not installed (it is in the test extra)")
    root = PKG.parent
    proc = subprocess.run([ruff, "check", "benchtool", "tests", "benchmarks"], cwd=root,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]
