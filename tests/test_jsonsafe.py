"""benchtool/jsonsafe.py: the one JSON hook and cleaner every writer uses, with each writer's options."""

from __future__ import annotations

import array
import json
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from benchtool.jsonsafe import finite_or_none, json_default, lenient_json_default


def test_numpy_scalars_and_arrays_become_python():
    doc = {"f": np.float32(0.5), "i": np.int64(3), "b": np.bool_(True),
           "a": np.array([[1, 2]], dtype=np.int32), "nan": np.array([np.nan])}
    text = json.dumps(doc, default=json_default)
    assert text == '{"f": 0.5, "i": 3, "b": true, "a": [[1, 2]], "nan": [NaN]}'


def test_paths_as_text_unless_refused():
    assert json.dumps(Path("/a/b"), default=json_default) == '"/a/b"'
    with pytest.raises(TypeError, match="not JSON serialisable: PosixPath"):
        json.dumps(Path("/a/b"), default=partial(json_default, paths=False))


def test_strict_refuses_the_rest_and_lenient_writes_its_text():
    with pytest.raises(TypeError, match="not JSON serialisable: set"):
        json.dumps({1, 2}, default=json_default)
    assert json.dumps({"s": complex(1, 2)}, default=lenient_json_default) == '{"s": "(1+2j)"}'
    assert json.dumps(b"ab", default=lenient_json_default) == '"b\'ab\'"'


def test_the_plants_record_options():
    record = partial(json_default, text_bytes=True, duck=True, otherwise="str")
    doc = {"name": b"ETC_K\x00\x00", "arr": array.array("d", [1.5]), "np": np.float64(2.0), "p": Path("x")}
    assert json.dumps(doc, default=record) == '{"name": "ETC_K", "arr": [1.5], "np": 2.0, "p": "x"}'


def test_finite_or_none():
    doc = {1: (np.float64("nan"), math.inf, np.int16(4)), "a": np.array([1.0, np.inf]), "p": Path("q")}
    assert finite_or_none(doc) == {"1": [None, None, 4], "a": [1.0, None], "p": "q"}
    kept = finite_or_none(doc, arrays=False, paths=False, str_keys=False)
    assert list(kept) == [1, "a", "p"] and kept[1] == [None, None, 4]
    assert isinstance(kept["a"], np.ndarray) and kept["p"] == Path("q")
