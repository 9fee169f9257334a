"""Documented JSON records: a TypedDict whose every field says what it is, rendered to Markdown.

A record's type is its schema. Each field is annotated `Annotated[T, Doc("what it is")]`; fields a record may
lack are `NotRequired` (or the TypedDict is `total=False`). `render_markdown(Type)` lists every field, nested
records and lists of records as dotted paths (`run.index`, `reference.steps[].hold_s`), with its JSON type,
whether it is always there and its meaning. The pages under docs/ hold that render between markers

    <!-- schema: benchtool.records.sidecar_schema.Sidecar -->
    ...
    <!-- /schema -->

so the documented schema cannot drift from the type: tests/test_schema_docs.py compares every such block with
a fresh render, and `python -m benchtool.records.schema docs/*.md` rewrites them. Nothing here imports the
records it renders: the markers name them, and they are imported by name only when a page is rendered.
"""

from __future__ import annotations

import importlib
import re
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NotRequired, Required, Union, get_args, get_origin, get_type_hints


@dataclass(frozen=True)
class Doc:
    """A field's meaning, as `Annotated[T, Doc("...")]` (units in the field's name or here)."""

    text: str


def _is_record(tp: Any) -> bool:
    return typing.is_typeddict(tp)


def _strip(tp: Any) -> tuple[Any, str]:
    """(the bare type, its Doc text) of an annotation: Annotated, Required and NotRequired unwrapped."""
    doc = ""
    while True:
        origin = get_origin(tp)
        if origin is typing.Annotated:
            doc = next((m.text for m in tp.__metadata__ if isinstance(m, Doc)), doc)
            tp = tp.__origin__
        elif origin in (Required, NotRequired):
            tp = get_args(tp)[0]
        else:
            return tp, doc


def json_type(tp: Any) -> str:
    """The JSON type of a Python annotation, in words: string, number, array of ..., "a" or "b", ..."""
    tp, _ = _strip(tp)
    if tp is Any:
        return "any"
    if tp is type(None):
        return "null"
    simple = {str: "string", int: "integer", float: "number", bool: "boolean"}
    if tp in simple:
        return simple[tp]
    if _is_record(tp):
        return "object"
    origin, args = get_origin(tp), get_args(tp)
    if origin is Literal:
        return " or ".join(f'`"{a}"`' if isinstance(a, str) else f"`{a!r}`" for a in args)
    if origin in (Union, types.UnionType):
        return " or ".join(json_type(a) for a in args)
    if origin is list:
        inner = json_type(args[0]) if args else "any"
        return f"array of {inner}" + ("s" if _is_record(_strip(args[0])[0]) else "")
    if origin is dict:
        typed = len(args) == 2 and _strip(args[1])[0] is not Any
        return f"object of {json_type(args[1])}" if typed else "object"
    if tp is dict:
        return "object"
    raise TypeError(f"no JSON type for {tp!r}")


def _record_inside(tp: Any) -> tuple[Any, str] | None:
    """(the record, the path suffix) a field holds: a record ("") or a list of records ("[]"), also when
    the field may be null."""
    tp, _ = _strip(tp)
    if get_origin(tp) in (Union, types.UnionType):
        inner = [a for a in get_args(tp) if a is not type(None)]
        if len(inner) != 1:
            return None
        tp = _strip(inner[0])[0]
    if _is_record(tp):
        return tp, ""
    if get_origin(tp) is list and get_args(tp) and _is_record(_strip(get_args(tp)[0])[0]):
        return _strip(get_args(tp)[0])[0], "[]"
    return None


def fields(record: Any, prefix: str = "") -> list[tuple[str, str, bool, str]]:
    """(path, JSON type, always there, meaning) of every field of `record`, nested records expanded after
    their own row, in the record's order."""
    hints = get_type_hints(record, include_extras=True)
    out = []
    for name, tp in hints.items():
        _, doc = _strip(tp)
        if not doc:
            raise TypeError(f"{record.__name__}.{name}: no Doc (every field says what it is)")
        path = f"{prefix}{name}"
        out.append((path, json_type(tp), name in record.__required_keys__, doc))
        inner = _record_inside(tp)
        if inner is not None:
            out += fields(inner[0], f"{path}{inner[1]}.")
    return out


def problems(record: Any, data: Any, prefix: str = "") -> list[str]:
    """What in `data` (a record as read from JSON) the type does not declare, or lacks of what it requires,
    as dotted paths: [] when the data keeps to the schema's fields (their values' types are not checked)."""
    if not isinstance(data, dict):
        return [f"{prefix or '.'}: not an object"]
    hints = get_type_hints(record, include_extras=True)
    out = [f"{prefix}{k}: not in {record.__name__}" for k in data if k not in hints]
    out += [f"{prefix}{k}: missing" for k in hints if k in record.__required_keys__ and k not in data]
    for name, tp in hints.items():
        inner, value = _record_inside(tp), data.get(name)
        if inner is None or value is None:
            continue
        if inner[1]:
            for i, item in enumerate(value if isinstance(value, list) else []):
                out += problems(inner[0], item, f"{prefix}{name}[{i}].")
        else:
            out += problems(inner[0], value, f"{prefix}{name}.")
    return out


def render_markdown(record: Any) -> str:
    """The record as a Markdown table: field, type, present, meaning (its docstring's first paragraph
    above it)."""
    head = (record.__doc__ or "").strip().split("\n\n")[0]
    lines = [" ".join(head.split()) + " A nested field marked always is there whenever its parent is; a "
             "reader allows for every optional one.", "",
             "| field | type | present | meaning |", "|---|---|---|---|"]
    for path, kind, always, doc in fields(record):
        lines.append(f"| `{path}` | {kind} | {'always' if always else 'optional'} | "
                     f"{doc.replace('|', chr(92) + '|')} |")
    return "\n".join(lines) + "\n"


_BLOCK = re.compile(r"(<!-- schema: (?P<name>[\w.]+) -->\n)(?P<body>.*?)(<!-- /schema -->)", re.S)


def load_record(dotted: str) -> Any:
    module, _, name = dotted.rpartition(".")
    return getattr(importlib.import_module(module), name)


def rendered_page(text: str) -> str:
    """`text` with every schema block replaced by a fresh render of the record its marker names."""
    return _BLOCK.sub(lambda m: m.group(1) + render_markdown(load_record(m.group("name"))) + m.group(4), text)


def schema_blocks(text: str) -> list[str]:
    """The records a page's schema markers name, in order."""
    return [m.group("name") for m in _BLOCK.finditer(text)]


def main(paths: list[str]) -> int:
    """Rewrite the schema blocks of each page; prints the pages changed."""
    for p in map(Path, paths):
        text = p.read_text(encoding="utf-8")
        new = rendered_page(text)
        if new != text:
            p.write_text(new, encoding="utf-8")
            print(f"{p}: schema blocks rewritten")
    return 0


if __name__ == "__main__":  # through the imported module: the records' Doc is that module's class
    import benchtool.records.schema as schema

    raise SystemExit(schema.main(sys.argv[1:]))
