"""CSV text of numpy columns, every value written as Python's `str()` writes it: what pymavlink's
mavlogdump prints (it prints `str(value)`), so a benchtool CSV and mavlogdump's agree as text, not only as
numbers, and every float reads back as the same double.

The fast path is column by column with pyarrow's compute kernels (they release the GIL):
- integers: arrow's decimal text, which is Python's;
- floats: arrow's shortest round-trip text. Its digits are Python's `repr` digits (both shortest, closest to
  the double), and so is its layout for non-integral magnitudes in [1e-4, 1e10): a column of only those
  is left to arrow's CSV writer as numbers. In the others, integral values below 1e10 get Python's ".0"
  (`100.0` where arrow writes `100`), NaN is `nan`, and the few others (tiny, huge, -0.0, inf: arrow's
  exponents and thresholds differ from Python's) go through `float.__repr__` itself;
- text: quoted by the `csv` module's rules (only where a delimiter, a quote or a line break needs it).
Arrow's CSV writer then writes the rows (unquoted: every field is final text or a number); a chunk with a
quoted field is joined row-wise with a compute kernel instead (arrow's writer would quote every text field).
Without pyarrow, and for small tables (where importing it would cost more than it saves), the same text
is made with plain Python, chunk by chunk (slower per value, identical bytes).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np

Columns = dict[str, np.ndarray]

#: non-integral magnitudes in this window: arrow's float text is Python's repr (positional, same digits)
_POSITIONAL_LOW, _POSITIONAL_HIGH = 1e-4, 1e10
_CHUNK_ROWS = 1 << 17  # rows formatted at a time: the text of a chunk stays a few tens of MB at most
#: smaller tables are written by the Python path: importing pyarrow's compute module (~0.1 s) would cost
#: more than it saves, and a short export starts in well under a second
ARROW_MIN_VALUES = 200_000


def header_line(names: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(names)
    return buf.getvalue()


def write_csv(cols: Columns, path: str | Path) -> None:
    """`cols` (equal-length numpy columns: ints, floats, or objects holding str) as a CSV file."""
    names = list(cols)
    rows = len(next(iter(cols.values()))) if cols else 0
    fast = rows * len(names) >= ARROW_MIN_VALUES and _have_arrow()
    with open(path, "wb") as fh:
        fh.write(header_line(names).encode())
        for start in range(0, rows, _CHUNK_ROWS):
            chunk = [np.asarray(cols[c][start : start + _CHUNK_ROWS]) for c in names]
            if fast:
                _write_arrow(chunk, fh)
            else:
                fh.write(_rows_python(chunk))


def _have_arrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


# --- the arrow path ------------------------------------------------------------------------------------

def _write_arrow(chunk: list[np.ndarray], fh) -> None:
    """The CSV rows of equal-length columns, each ended by a newline, written to `fh`.

    Integers and floats whose arrow text is Python's go to arrow's CSV writer as numbers, the other float
    columns as their corrected text (arrow's writer formats numbers as its cast to string does); when a
    text field needs quotes (arrow's writer would quote every text field, or refuse), the rows are joined
    with a compute kernel instead."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    cells = [column_cells(c) for c in chunk]
    if any(quoted for _, quoted in cells):
        fh.write(_joined_rows([a for a, _ in cells]))
        return
    table = pa.Table.from_arrays([a for a, _ in cells], names=[f"c{i}" for i in range(len(cells))])
    options = pacsv.WriteOptions(include_header=False, quoting_style="none")
    pacsv.write_csv(table, fh, write_options=options)


def _joined_rows(cells: list):
    import pyarrow as pa
    import pyarrow.compute as pc

    texts = [c if pa.types.is_string(c.type) else pc.cast(c, pa.string()) for c in cells]
    # the last field ends its line
    texts[-1] = pc.binary_join_element_wise(texts[-1], _scalar(""), _scalar("\n"))
    rows = pc.binary_join_element_wise(*texts, _scalar(",")) if len(texts) > 1 else texts[0]
    if isinstance(rows, pa.ChunkedArray):
        rows = rows.combine_chunks()
    offsets = np.frombuffer(rows.buffers()[1], dtype=np.int32, count=len(rows) + 1, offset=rows.offset * 4)
    return memoryview(rows.buffers()[2])[int(offsets[0]) : int(offsets[-1])]


def column_cells(values: np.ndarray):
    """One column as an arrow array whose CSV text is Python's `str()` of each value: numbers where
    arrow's text is Python's, else strings; and whether any of its fields is quoted."""
    kind = values.dtype.kind
    if kind in "iub":
        return _arrow_numbers(values.astype(np.uint8) if kind == "b" else values), False
    if kind == "f":
        x = np.ascontiguousarray(values, dtype=np.float64)
        integral, exact = _float_classes(x)
        if not integral.any() and exact.all():
            return _arrow_numbers(x), False
        return float_text(x), False
    fields = [_csv_field(v) for v in values.tolist()]
    return _arrow_str(fields), any(f[:1] == '"' for f in fields)


def _float_classes(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(integral below 1e10, not -0.0: arrow writes the digits without Python's ".0";
    non-integral in [1e-4, 1e10): arrow's text is Python's)."""
    mag = np.abs(x)
    with np.errstate(invalid="ignore"):
        whole = x == np.trunc(x)
        integral = whole & (mag < _POSITIONAL_HIGH) & ~((x == 0) & np.signbit(x))
        exact = (mag >= _POSITIONAL_LOW) & (mag < _POSITIONAL_HIGH) & ~whole
    return integral, exact


def float_text(values: np.ndarray):
    """Python's `repr` of every double in `values`, as an arrow string array (see the module's notes)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    x = np.ascontiguousarray(values, dtype=np.float64)
    text = pc.cast(_arrow_numbers(x), pa.string())
    integral, exact = _float_classes(x)
    nan = np.isnan(x)
    if integral.any():  # arrow's "100" is Python's "100.0"
        mask = _arrow_mask(integral)
        whole = pc.binary_join_element_wise(pc.filter(text, mask), _scalar(".0"), _scalar(""))
        text = pc.replace_with_mask(text, mask, whole)
    if nan.any():
        text = pc.replace_with_mask(text, _arrow_mask(nan), _arrow_str(["nan"] * int(nan.sum())))
    rest = ~(integral | exact | nan)
    if rest.any():  # rare in logs: tiny or huge magnitudes, -0.0, inf
        python = _arrow_str(list(map(float.__repr__, x[rest].tolist())))
        text = pc.replace_with_mask(text, _arrow_mask(rest), python)
    return text


def _arrow_numbers(values: np.ndarray):
    """A numeric numpy column as an arrow array over the same buffer (pa.array would import pandas)."""
    import pyarrow as pa

    flat = np.ascontiguousarray(values)
    return pa.Array.from_buffers(pa.from_numpy_dtype(flat.dtype), flat.size, [None, pa.py_buffer(flat)])


def _arrow_mask(mask: np.ndarray):
    """A numpy bool array as an arrow boolean array (bits, least significant first)."""
    import pyarrow as pa

    bits = np.packbits(mask, bitorder="little")
    return pa.Array.from_buffers(pa.bool_(), mask.size, [None, pa.py_buffer(bits)])


def _scalar(text: str):
    """An arrow string scalar (made from an array: a Python str argument would import pandas)."""
    return _arrow_str([text])[0]


def _arrow_str(items: list[str]):
    """Python strings as an arrow string array (built from buffers: pa.array would import pandas)."""
    import pyarrow as pa

    encoded = [s.encode() for s in items]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int64)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
    return pa.Array.from_buffers(pa.large_string(), len(encoded), buffers).cast(pa.string())


# --- the plain Python path (no pyarrow) ----------------------------------------------------------------

def _rows_python(chunk: list[np.ndarray]) -> bytes:
    texts = [_small_int_text(c) if c.dtype.kind in "iub" and c.dtype.itemsize <= 2 else
             list(map(_formatter(c), c.tolist())) for c in chunk]
    return "".join(line + "\n" for line in map(",".join, zip(*texts))).encode()


def _small_int_text(values: np.ndarray) -> list[str]:
    """Integers of 8 or 16 bits (and bools, as 0/1) by lookup in a table of their texts: ~4x `str()`."""
    return _SMALL_INT_TEXT()[values.astype(np.int64) + 32768].tolist()


@lru_cache(maxsize=1)
def _SMALL_INT_TEXT() -> np.ndarray:  # noqa: N802  (a constant, made on first use: ~20 ms, ~6 MB)
    return np.array([str(i) for i in range(-32768, 65536)], dtype=object)


def _formatter(values: np.ndarray) -> Callable[[object], str]:
    kind = values.dtype.kind
    if kind == "f":
        return float.__repr__
    if kind in "iu":
        return int.__repr__
    if kind == "b":
        return lambda v: "1" if v else "0"
    return _csv_field


def _csv_field(value: object) -> str:
    """One text field as the csv module writes it (QUOTE_MINIMAL): quoted only when it must be."""
    text = value if isinstance(value, str) else str(value)
    if any(ch in text for ch in ',"\r\n'):
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([text])  # the terminator decides what needs quotes
        return buf.getvalue()[:-1]
    return text
