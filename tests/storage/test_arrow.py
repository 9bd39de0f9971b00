"""vlaprobe.storage.arrow against pyarrow's own converters: the same arrays and the same NumPy values, without
importing pandas."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from vlaprobe.storage import arrow

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

RNG = np.random.default_rng(0)
CASES = [
    (RNG.standard_normal(7), None),
    (RNG.standard_normal(7), pa.float32()),  # narrowed as pyarrow narrows it
    (RNG.standard_normal(7).astype(np.float32), pa.float64()),
    (RNG.standard_normal(5).astype(np.float32), None),
    (np.array([np.nan, np.inf, -0.0, 1.0]), None),  # NaN stays a value, not a null
    (np.arange(5), None),
    (np.arange(5, dtype=np.int32), pa.int32()),
    (np.arange(5), pa.int32()),  # an integer cast: pyarrow's (it checks overflow)
    (np.arange(3, dtype=np.uint8), None),
    (np.array([], np.float64), None),
    (np.array([True, False, True] * 5), None),
    (np.where(RNG.random(9) > 0.5, "test", "train"), None),
    (["a", "bé", ""], pa.string()),
    (["x"] * 4, pa.large_string()),
    ([b"\x00\x01", b""], pa.binary()),
    ([], pa.string()),
    ([1, 2], pa.int64()),  # a Python list of numbers: pyarrow's
    (["a", None], pa.string()),  # a null: pyarrow's
]


@pytest.mark.parametrize("values,typ", CASES)
def test_arrays_are_pyarrows(values, typ):
    ours, ref = arrow.array(values, typ), pa.array(values, type=typ)
    assert ours.type == ref.type and len(ours) == len(ref) and ours.null_count == ref.null_count
    assert ours.to_pylist() == ref.to_pylist() or np.array_equal(
        ours.to_numpy(zero_copy_only=False), ref.to_numpy(zero_copy_only=False), equal_nan=True
    )
    # the same array, stored alike: no validity bitmap where pyarrow writes none
    assert (ours.buffers()[0] is None) == (ref.buffers()[0] is None)


@pytest.mark.parametrize("values,typ", CASES)
def test_numpy_values_are_pyarrows(values, typ):
    ref = pa.array(values, type=typ)
    for col in (
        ref,
        ref.slice(1),
        pa.chunked_array([ref, ref]),
        pa.chunked_array([ref.slice(1)]),
        pa.chunked_array([], type=ref.type),
    ):
        ours, theirs = arrow.to_numpy(col), col.to_numpy(zero_copy_only=False)
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape, col
        if ours.dtype == object:
            assert list(ours) == list(theirs)
        else:
            assert np.array_equal(ours, theirs, equal_nan=True)


def test_fixed_size_lists_flatten_to_the_same_matrix():
    x = RNG.standard_normal((6, 4)).astype(np.float32)
    col = pa.FixedSizeListArray.from_arrays(arrow.array(x.reshape(-1), pa.float32()), 4)
    assert col.equals(pa.FixedSizeListArray.from_arrays(pa.array(x.reshape(-1), type=pa.float32()), 4))
    assert np.array_equal(arrow.to_numpy(col.slice(2).flatten()).reshape(4, 4), x[2:])


def test_conversions_import_no_pandas():
    # pyarrow's converters import pandas on first use (0.3-0.4 s of a short job); these do not
    code = (
        "import sys, numpy as np, pyarrow as pa; from vlaprobe.storage import arrow; "
        "a = arrow.array(np.arange(4.0)); s = arrow.array(['x', 'y'], pa.string()); "
        "b = arrow.array(np.array([True, False])); arrow.to_numpy(pa.chunked_array([a, a])); "
        "arrow.to_numpy(s); arrow.to_numpy(b); assert 'pandas' not in sys.modules, 'pandas was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    ref = "import sys, numpy as np, pyarrow as pa; pa.array(np.arange(4.0)); assert 'pandas' in sys.modules"
    subprocess.run([sys.executable, "-c", ref], check=True)  # why this module exists: pyarrow's does
