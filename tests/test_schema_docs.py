"""The documented schemas are the types' renders (benchtool.records.schema): a page cannot drift from its
type."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, NotRequired, TypedDict, get_args

import pytest

from benchtool.records.schema import Doc, fields, rendered_page, schema_blocks

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGES = sorted(DOCS.glob("*.md"))


@pytest.mark.parametrize("page", [p for p in PAGES if schema_blocks(p.read_text(encoding="utf-8"))],
                         ids=lambda p: p.name)
def test_each_schema_block_is_the_render_of_its_type(page):
    text = page.read_text(encoding="utf-8")
    assert rendered_page(text) == text, (
        f"docs/{page.name}: a schema block differs from its type's render; run "
        f"python -m benchtool.records.schema docs/*.md")


def test_the_records_are_documented_where_the_issue_asks():
    named = {name for p in PAGES for name in schema_blocks(p.read_text(encoding="utf-8"))}
    assert {"benchtool.records.sidecar_schema.Sidecar", "benchtool.analysis.fit_result.FitResult",
            "benchtool.analysis.fit_result.FitSummary"} <= named


class _Inner(TypedDict):
    """Inner."""

    x_m: Annotated[float, Doc("a length")]


class _Outer(TypedDict, total=False):
    """Outer."""

    kind: Annotated[Literal["a", "b"], Doc("which")]
    inner: Annotated[_Inner | None, Doc("one inner")]
    many: Annotated[list[_Inner], Doc("a list")]
    counts: Annotated[dict[str, int], Doc("per name")]
    maybe: NotRequired[Annotated[str, Doc("sometimes | never")]]


def test_the_render_expands_nested_records_and_says_what_is_optional():
    assert fields(_Outer) == [
        ("kind", '`"a"` or `"b"`', False, "which"),
        ("inner", "object or null", False, "one inner"),
        ("inner.x_m", "number", True, "a length"),
        ("many", "array of objects", False, "a list"),
        ("many[].x_m", "number", True, "a length"),
        ("counts", "object of integer", False, "per name"),
        ("maybe", "string", False, "sometimes | never"),
    ]
    page = "a\n<!-- schema: test_schema_docs._Outer -->\nstale\n<!-- /schema -->\nb\n"
    out = rendered_page(page)
    assert "stale" not in out and out.startswith("a\n<!-- schema:") and out.endswith("<!-- /schema -->\nb\n")
    assert "| `maybe` | string | optional | sometimes \\| never |" in out


def test_a_field_without_doc_is_refused():
    class Bare(TypedDict):
        """Bare."""

        x: int

    with pytest.raises(TypeError, match="Bare.x: no Doc"):
        fields(Bare)


def test_the_sidecar_type_matches_what_its_reader_checks():
    from benchtool.records import sidecar
    from benchtool.records.sidecar_schema import Outcome, Sidecar

    assert set(sidecar.REQUIRED_FIELDS) == Sidecar.__required_keys__
    assert sidecar.OUTCOMES == get_args(Outcome) == ("running", "completed", "aborted", "failed")


def test_the_module_rewrites_a_stale_page(tmp_path, capsys):
    from benchtool.records import schema

    page = tmp_path / "page.md"
    page.write_text("# x\n<!-- schema: test_schema_docs._Outer -->\nstale\n<!-- /schema -->\n",
                    encoding="utf-8")
    assert schema.main([str(page)]) == 0
    assert "schema blocks rewritten" in capsys.readouterr().out
    text = page.read_text(encoding="utf-8")
    assert "stale" not in text and "| `inner.x_m` | number | always | a length |" in text
    assert schema.main([str(page)]) == 0 and capsys.readouterr().out == ""  # nothing to do the second time
