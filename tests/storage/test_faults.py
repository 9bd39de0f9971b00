"""Fault injection on a real rollout shard: each damaged copy fails the feature stage at its first read,
with a message naming the file (and column and row where there is one), and leaves no output behind."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vlaprobe.features import run_feature_shard
from vlaprobe.storage.contracts import ContractError
from vlaprobe.storage.frames import FrameImageError
from vlaprobe.storage.parquet import DamagedFileError

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator

ENTRY = {"name": "rp", "kind": "random_projection", "dim": 8, "seed": 0}


def flip_bit_in(column: str):
    """One flipped bit in the middle of ``column``'s first data page (a column the feature stage reads)."""

    def flip(src, dst) -> None:
        meta = pq.ParquetFile(src).metadata.row_group(0)
        chunk = next(
            meta.column(i) for i in range(meta.num_columns) if meta.column(i).path_in_schema == column
        )
        data = bytearray(src.read_bytes())
        data[chunk.data_page_offset + chunk.total_compressed_size // 2] ^= 0x04
        dst.write_bytes(bytes(data))

    return flip


def rewrite(src, dst, change) -> None:
    table = pq.read_table(src)
    pq.write_table(change(table).replace_schema_metadata(table.schema.metadata), dst)


def set_value(table: pa.Table, column: str, row: int, value) -> pa.Table:
    values = table.column(column).to_pylist()
    values[row] = value
    return table.set_column(
        table.schema.get_field_index(column), column, pa.array(values, table.schema.field(column).type)
    )


FAULTS = {
    "one flipped bit in an image page": (flip_bit_in("image"), DamagedFileError, r"{path}: damaged"),
    "truncated file": (
        lambda s, d: d.write_bytes(s.read_bytes()[: len(s.read_bytes()) // 2]),
        DamagedFileError,
        r"{path}: damaged",
    ),
    "value_mc 1.0 on a failed episode": (
        lambda s, d: rewrite(s, d, lambda t: set_value(t, "value_mc", 3, 1.0)),
        ContractError,
        r"{path}: column 'value_mc', row 3",
    ),
    "a gap in t": (
        lambda s, d: rewrite(s, d, lambda t: set_value(t, "t", 2, 7)),
        ContractError,
        r"{path}: episode .*: frames must be t = 0..T-1 once each",
    ),
    "a duplicated frame": (
        lambda s, d: rewrite(s, d, lambda t: set_value(t, "t", 2, 1)),
        ContractError,
        r"{path}: episode .*t = 1 appears twice",
    ),
    "no value_mc column": (
        lambda s, d: rewrite(s, d, lambda t: t.drop_columns(["value_mc"])),
        ContractError,
        r"{path} breaks the rollout contract: missing column 'value_mc'",
    ),
    "a broken PNG cell": (
        lambda s, d: rewrite(s, d, lambda t: set_value(t, "image", 4, b"\x89PNG broken")),
        FrameImageError,
        r"{path}: column 'image', episode .*, t = 4: not a valid PNG",
    ),
    "an empty shard": (
        lambda s, d: rewrite(s, d, lambda t: t.slice(0, 0)),
        ContractError,
        r"{path}: empty rollout shard",
    ),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_damaged_rollout_shard_fails_its_first_read(rollout, tmp_path, fault):
    make, error, message = FAULTS[fault]
    bad = tmp_path / "bad.parquet"
    make(rollout, bad)
    out = tmp_path / "features.parquet"
    import re

    with pytest.raises(error, match=message.format(path=re.escape(str(bad)))):
        run_feature_shard(ENTRY, str(bad), {"features": str(out)})
    assert not out.exists() and not list(tmp_path.glob(".features*"))  # no partial output, no temp file


def test_a_flipped_bit_in_a_small_table_fails_the_merge(tmp_path):
    """Online episodes, goal-swap scores and diagnostics are written with page checksums too: one flipped
    bit in an episodes file fails the merge naming the file, where polars' own reader would return a value."""
    import re

    import polars as pl

    from vlaprobe.online import load_episodes
    from vlaprobe.storage import parquet

    good = tmp_path / "greedy.parquet"
    parquet.write_frame(pl.DataFrame({"episode_seed": list(range(1000, 1400)), "wall_s": [0.5] * 400}), good)
    bad = tmp_path / "bad.parquet"
    flip_bit_in("episode_seed")(good, bad)
    changed = pl.read_parquet(bad)  # polars verifies no checksum: it reads the changed cell without a word
    assert not changed.equals(pl.read_parquet(good))
    with pytest.raises(DamagedFileError, match=re.escape(str(bad)) + ": damaged"):
        load_episodes([str(bad)])
