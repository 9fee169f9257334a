"""benchtool/out_folder.py: the one helper that makes output folders, with each layer's error type."""

from __future__ import annotations

import pytest

from benchtool.out_folder import check_out_folder, make_out_folder


class Refused(Exception):
    pass


def test_creates_the_folder_and_returns_what_it_made_deepest_last(tmp_path):
    out = tmp_path / "a" / "b"
    assert make_out_folder(out, error=Refused) == [tmp_path / "a", out]
    assert out.is_dir()
    assert make_out_folder(out, error=Refused) == []  # there already: nothing created, no error


def test_a_file_in_the_way_is_refused_naming_the_flag(tmp_path):
    f = tmp_path / "f"
    f.write_text("x", encoding="utf-8")
    with pytest.raises(Refused, match=rf"^--out {f} exists and is not a folder$"):
        make_out_folder(f, error=Refused)
    with pytest.raises(Refused, match=rf"^{f} exists and is not a folder$"):
        check_out_folder(f, flag=None, error=Refused)
    assert check_out_folder(tmp_path / "new", error=Refused) == tmp_path / "new"
    assert not (tmp_path / "new").exists()  # the check creates nothing


def test_an_impossible_place_names_the_reason(tmp_path):
    (tmp_path / "f").write_text("x", encoding="utf-8")
    with pytest.raises(Refused, match=r"^cannot create --dir .*f/sub: Not a directory$"):
        make_out_folder(tmp_path / "f" / "sub", flag="--dir", error=Refused)
