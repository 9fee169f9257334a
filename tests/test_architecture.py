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
    # what runs on a board: rendered from the contract and the model, never from the host or the plant
    "firmware": {"sim", "devices", "plant", "procedures", "records", "analysis", "report", "cli", "simboard"},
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


#: what the leaves importable from every layer may import: the standard library's, never benchtool's
LEAF_IMPORTS = {"__future__", "re", "math", "os", "sys", "collections.abc", "functools", "pathlib", "typing"}


@pytest.mark.parametrize("leaf", ["units.py", "jsonsafe.py", "out_folder.py"])
def test_leaves_import_no_benchtool_module(leaf):
    """benchtool/units.py (and the JSON and output-folder helpers) are importable from every layer, model
    included, because they import nothing of benchtool (and nothing outside the standard library)."""
    tree = ast.parse((PKG / leaf).read_text(encoding="utf-8"))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported <= LEAF_IMPORTS, f"{leaf} imports {sorted(imported - LEAF_IMPORTS)}"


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


# --- import circles inside a layer ----------------------------------------------------------------------

def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in PKG.rglob("*.py")}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(path: Path, *, module_level: bool, name: str | None = None) -> set[str]:
    """The benchtool modules `path` (module `name`) imports at run time (`if TYPE_CHECKING:` blocks never
    run), at module level only or anywhere (inside functions too: how the existing circles are broken)."""
    me = name or _module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.orelse:
                    visit_one(stmt)
            else:
                visit_one(child)

    def visit_one(node: ast.AST) -> None:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) and module_level:
            return
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES)
        visit(node)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return {m for m in out if m in MODULES and m != me}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and (PKG / parts[1]).is_dir() else None


def _circles(*, module_level: bool) -> list[frozenset[str]]:
    """The circles of imports within each layer."""
    return _strongly_connected(
        {m: {d for d in _imports(p, module_level=module_level) if _layer(d) == _layer(m) is not None}
         for m, p in MODULES.items()})


def _strongly_connected(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[frozenset[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


#: The circles there were when this rule came in (#17), each broken by an import inside a function. A circle
#: may shrink or go (no list change needed); a new one, or a module joining one, fails. All five are gone.
ALLOWED_CIRCLES: dict[frozenset[str], str] = {}


def test_no_import_circle_at_module_level():
    """A circle of module-level imports makes the import order matter: none, no exceptions."""
    assert _circles(module_level=True) == []


def test_no_import_circle_inside_a_layer():
    """Counting imports inside functions too: a circle broken by a deferred import is still a circle."""
    new = [sorted(c) for c in _circles(module_level=False)
           if not any(c <= allowed for allowed in ALLOWED_CIRCLES)]
    assert not new, f"import circles inside a layer (break them, or name them in ALLOWED_CIRCLES): {new}"


def test_the_circle_check_sees_a_circle(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("import benchtool.model.params\nif TYPE_CHECKING:\n    import benchtool.model.rules\n",
                 encoding="utf-8")
    b.write_text("def f():\n    from benchtool.model import mixer\n", encoding="utf-8")
    assert _imports(a, module_level=True, name="benchtool.model.a") == {"benchtool.model.params"}
    assert _imports(b, module_level=True, name="benchtool.model.b") == set()
    deferred = _imports(b, module_level=False, name="benchtool.model.b")
    assert deferred == {"benchtool.model", "benchtool.model.mixer"}  # the package's __init__ runs too
    assert _strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [frozenset("abc")]


# --- long functions -------------------------------------------------------------------------------------

MAX_FUNCTION_LINES = 80

#: The functions past 80 lines when this rule came in (#17), by path:qualified name. Shorter is always fine;
#: a new long function fails.
ALLOWED_LONG_FUNCTIONS = {
    "model/controller.py:control": "the control law tau = T(q) - D(x) w in one frame (the sim speed work "
                                   "shares its decomposition)",
    "records/tlog.py:locate_packets": "one vectorised pass over the file's bytes (decoder speed)",
    "sim/core.py:simulate": "the simulator's loop, kept in one frame for its locals' speed",
}


def _long_functions() -> dict[str, int]:
    out: dict[str, int] = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = str(path.relative_to(PKG))

        def walk(node: ast.AST, prefix: str, rel: str = rel) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                    n = child.end_lineno - child.lineno + 1
                    if n > MAX_FUNCTION_LINES:
                        out[f"{rel}:{prefix}{child.name}"] = n
                    walk(child, f"{prefix}{child.name}.")
                elif isinstance(child, ast.ClassDef):
                    walk(child, f"{prefix}{child.name}.")
                else:
                    walk(child, prefix)

        walk(ast.parse(path.read_text(encoding="utf-8")), "")
    return out


def test_no_function_past_80_lines():
    new = {k: n for k, n in _long_functions().items() if k not in ALLOWED_LONG_FUNCTIONS}
    assert not new, f"functions past {MAX_FUNCTION_LINES} lines (split them): {new}"


# --- one JSON sanitiser ------------------------------------------------------------------------------------

def _json_hook_defs(path: Path) -> list[str]:
    """Functions that turn numpy values into Python for JSON (isinstance of np.generic/np.ndarray, or a
    duck-typed .item()/.tolist() under hasattr): their home is benchtool/jsonsafe.py."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for call in ast.walk(node):
            if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and len(call.args) == 2):
                continue
            kind, arg = call.func.id, call.args[1]
            numpy_type = isinstance(arg, ast.Attribute) and arg.attr in ("generic", "ndarray")
            duck = isinstance(arg, ast.Constant) and arg.value in ("item", "tolist")
            if (kind == "isinstance" and numpy_type and "json" in ast.unparse(node).lower()) or (
                    kind == "hasattr" and duck):
                where = path.relative_to(PKG) if path.is_relative_to(PKG) else path.name
                found.append(f"{where}:{node.name}")
                break
    return found


def test_json_sanitising_is_written_once():
    copies = [f for p in sorted(PKG.rglob("*.py")) if p.name != "jsonsafe.py" for f in _json_hook_defs(p)]
    assert not copies, f"numpy-to-JSON sanitisers outside benchtool/jsonsafe.py (use it): {copies}"


def test_every_json_default_hook_is_jsonsafes():
    """json.dump(s)(..., default=X): X is str or jsonsafe's hook (by name, or bound to its options as
    `_json_default = partial(json_default, ...)`)."""
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        for call in ast.walk(ast.parse(source)):
            if isinstance(call, ast.Call) and ast.unparse(call.func) in ("json.dump", "json.dumps"):
                for kw in call.keywords:
                    text = ast.unparse(kw.value)
                    if kw.arg == "default" and text != "str" and "json_default" not in text:
                        bad.append(f"{path.relative_to(PKG)}: default={text}")
    assert not bad, f"JSON default hooks not from benchtool/jsonsafe.py: {bad}"


def test_the_json_check_sees_a_copy(tmp_path):
    copy = tmp_path / "copy.py"
    copy.write_text("import json\ndef _jsonable(o):\n    if isinstance(o, np.generic):\n"
                    "        return o.item()\n", encoding="utf-8")
    duck = tmp_path / "duck.py"
    duck.write_text("def _num(o):\n    if hasattr(o, 'item'):\n        return o.item()\n", encoding="utf-8")
    other = tmp_path / "other.py"
    other.write_text("def shape(o):\n    return isinstance(o, np.ndarray)\n", encoding="utf-8")
    assert _json_hook_defs(copy) == ["copy.py:_jsonable"]
    assert _json_hook_defs(duck) == ["duck.py:_num"]
    assert _json_hook_defs(other) == []
