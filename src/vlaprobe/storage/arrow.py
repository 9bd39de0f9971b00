"""Arrow <-> NumPy conversions that do not import pandas.

pyarrow's own converters (``pa.array``, ``Array.to_numpy``, ``pa.scalar``) import pandas on their first
call, to check whether their argument is a pandas object: a large share of a short job (a baseline feature
shard, a probe, a goal swap; ``benchmarks/arrow_conversions.py``). These build and read the same arrays through Arrow's
buffers, which pandas has no part in, and hand anything else (nulls, nested or temporal types, Python
objects) to pyarrow itself, so the result is always pyarrow's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

# Arrow types whose values are one fixed-width NumPy scalar each, stored as is in the data buffer
_NUMERIC = {
    pa.int8(): np.int8,
    pa.int16(): np.int16,
    pa.int32(): np.int32,
    pa.int64(): np.int64,
    pa.uint8(): np.uint8,
    pa.uint16(): np.uint16,
    pa.uint32(): np.uint32,
    pa.uint64(): np.uint64,
    pa.float16(): np.float16,
    pa.float32(): np.float32,
    pa.float64(): np.float64,
}
_BY_DTYPE = {np.dtype(v): k for k, v in _NUMERIC.items()}
_TEXT = {pa.string(): str, pa.large_string(): str, pa.binary(): bytes, pa.large_binary(): bytes}


def to_numpy(col: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """``col.to_numpy(zero_copy_only=False)``, value for value and dtype for dtype: numbers as a read-only
    view of the data buffer (one chunk) or a copy (several), booleans unpacked from their bits, strings and
    binaries as an object array of ``str`` / ``bytes``."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    n, typ = len(arr), arr.type
    if arr.null_count or typ not in _NUMERIC and typ != pa.bool_() and typ not in _TEXT:
        return col.to_numpy(zero_copy_only=False)
    if typ in _NUMERIC or typ == pa.bool_():
        dtype = np.dtype(_NUMERIC.get(typ, bool))
        buf = arr.buffers()[1]
        if buf is None or n == 0:
            return np.empty(0, dtype)
        if typ == pa.bool_():  # one bit a value, least significant first
            bits = np.unpackbits(np.frombuffer(buf, np.uint8), bitorder="little")
            return bits[arr.offset : arr.offset + n].astype(bool)
        return np.frombuffer(buf, dtype=dtype, count=n, offset=arr.offset * dtype.itemsize)
    out = np.empty(n, dtype=object)
    out[:] = arr.to_pylist()
    return out


def array(values: Any, type: pa.DataType | None = None) -> pa.Array:
    """``pa.array(values, type)``, for a 1-D NumPy array of numbers or booleans, or a sequence (or NumPy
    array) of ``str`` / ``bytes`` for a string or binary ``type``: built from buffers, the same array.
    Anything else goes to ``pa.array``."""
    vector = isinstance(values, np.ndarray) and values.ndim == 1
    if vector and values.dtype in _BY_DTYPE:
        target = type if type is not None else _BY_DTYPE[values.dtype]
        want = np.dtype(_NUMERIC[target]) if target in _NUMERIC else None
        # the same dtype, or a float narrowed or widened (the C cast pa.array does too); integer casts,
        # which pyarrow checks for overflow, and casts across kinds are pyarrow's
        if want is not None and (want == values.dtype or want.kind == values.dtype.kind == "f"):
            data = np.ascontiguousarray(values, dtype=want)
            return pa.Array.from_buffers(target, len(data), [None, pa.py_buffer(data)])
    if vector and values.dtype == bool and type in (None, pa.bool_()):
        bits = np.packbits(values, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), len(values), [None, pa.py_buffer(bits)])
    text = pa.string() if vector and values.dtype.kind == "U" and type is None else type
    if text in _TEXT and (not isinstance(values, np.ndarray) or values.dtype.kind in "OU"):
        items = values.tolist() if isinstance(values, np.ndarray) else list(values)
        if all(isinstance(v, _TEXT[text]) for v in items):
            return _text(items, text)
    return pa.array(values, type=type)


def _text(items: list, type: pa.DataType) -> pa.Array:
    """A string or binary array of ``items`` (no nulls): 32- or 64-bit offsets and the concatenated bytes."""
    data = [v.encode("utf-8") for v in items] if _TEXT[type] is str else items
    wide = type in (pa.large_string(), pa.large_binary())
    offsets = np.zeros(len(data) + 1, np.int64)
    np.cumsum([len(v) for v in data], out=offsets[1:])
    if not wide and offsets[-1] > np.iinfo(np.int32).max:
        return pa.array(items, type=type)  # pyarrow's own error (or chunking) for too much data
    offsets = offsets if wide else offsets.astype(np.int32)
    return pa.Array.from_buffers(type, len(data), [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(data))])
