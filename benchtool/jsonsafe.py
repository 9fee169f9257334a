"""The one `default=` hook for `json.dump`: numpy scalars and arrays, paths, and what else a writer accepts.

Importable from every layer (it imports no benchtool module, and numpy only when the caller already has:
an object cannot be a numpy one before numpy is imported). The writers differ in what they do with the
rest, so the differences are options, not copies:

- `paths`: a path (anything with `__fspath__`) as its text (every writer but the inertia document);
- `text_bytes`: bytes as Latin-1 text with trailing NULs cut (the plant's record of MAVLink fields, whose
  char arrays pymavlink hands over as bytes);
- `duck`: anything else with `tolist()` or `item()` through it (the plant's record: array.array, memoryview);
- `otherwise`: "raise" (a TypeError naming the type: a record that must stay machine-readable) or "str"
  (the text of anything else: headers and logs written for people).

NaN and infinities are not the hook's business (`json` writes Python floats itself, as NaN/Infinity, which
strict readers such as jq refuse): `finite_or_none` copies a document with them as null, for the writers
that promise strict JSON.
"""

from __future__ import annotations

import math
import sys
from functools import partial
from pathlib import PurePath
from typing import Any, Literal

__all__ = ["finite_or_none", "json_default", "lenient_json_default"]


def json_default(o: Any, *, paths: bool = True, text_bytes: bool = False, duck: bool = False,
                 otherwise: Literal["raise", "str"] = "raise") -> Any:
    """`json.dump(..., default=json_default)`: `o` as something json can write, or TypeError."""
    if text_bytes and isinstance(o, bytes | bytearray):
        return o.decode("latin-1").rstrip("\x00")
    np = sys.modules.get("numpy")
    if np is not None:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    if duck:
        if hasattr(o, "tolist"):
            return o.tolist()
        if hasattr(o, "item"):
            return o.item()
    if paths and hasattr(o, "__fspath__"):
        return str(o)
    if otherwise == "str":
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


#: numpy and paths converted, anything else as its text (never raises)
lenient_json_default = partial(json_default, otherwise="str")


def finite_or_none(o: Any, *, arrays: bool = True, paths: bool = True, str_keys: bool = True) -> Any:
    """A copy of `o` for strict JSON: NaN and infinities as None, numpy scalars as Python numbers, tuples as
    lists; numpy arrays as lists (`arrays`), paths as text (`paths`), dict keys as text (`str_keys`).
    The simulator's sweep keeps the last three as they are (its keys are text already)."""
    if isinstance(o, dict):
        return {(str(k) if str_keys else k): finite_or_none(v, arrays=arrays, paths=paths, str_keys=str_keys)
                for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [finite_or_none(v, arrays=arrays, paths=paths, str_keys=str_keys) for v in o]
    np = sys.modules.get("numpy")
    if np is not None:
        if arrays and isinstance(o, np.ndarray):
            return finite_or_none(o.tolist(), arrays=arrays, paths=paths, str_keys=str_keys)
        if isinstance(o, np.generic):
            o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if paths and isinstance(o, PurePath):
        return str(o)
    return o
