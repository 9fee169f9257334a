"""The one-way dependencies of docs/architecture.md, checked on the source (ast, no imports run)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "benchtool"

#: layer -> layers it must never import
FORBIDDEN = {
    "model": {"sim", "devices", "plant", "procedures", "records", "analysis", "report", "cli", "simboard"},
    "protocols": {"sim", "devices", "plant", "procedures", "records", "analysis", "report", "cli",
                  "simboard"},
    "sim": {"devices", "plant", "procedures", "records", "analysis", "report", "cli", "simboard"},
    "analysis": {"devices", "plant", "procedures", "cli", "simboard"},
    "report": {"devices", "plant", "procedures", "cli", "simboard"},
    "records": {"devices", "plant", "procedures", "report", "cli", "simboard"},
    "plant": {"devices", "procedures", "cli", "simboard"},
    "devices": {"plant", "procedures", "cli", "simboard"},
    "procedures": {"cli", "simboard"},
    # the in-process bench joins the two ends of the wire (plant behind the device ports): the only layer
    # that may import both, and nothing but tests and cli may import it
    "simboard": {"records", "analysis", "report", "cli"},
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


def test_units_is_a_leaf():
    """benchtool/units.py is importable from every layer (model included) because it imports nothing."""
    tree = ast.parse((PKG / "units.py").read_text(encoding="utf-8"))
    imported = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    assert all(isinstance(n, ast.ImportFrom) and n.module == "__future__" for n in imported)


def test_standard_gravity_is_written_once():
    copies = [str(p.relative_to(PKG)) for p in PKG.rglob("*.py")
              if p.name != "units.py" and "9.80665" in p.read_text(encoding="utf-8")]
    assert not copies, f"standard gravity written outside benchtool/units.py: {copies}"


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
