"""Parquet I/O of every table the DAG writes (rollout and feature shards, journals, probe predictions,
online episodes, goal-swap scores, diagnostics): written with page checksums (CRC32) and read verifying them,
so a damaged file fails naming its path instead of feeding changed cells to a later stage."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

WRITE_OPTIONS = {"compression": "zstd", "write_page_checksum": True}


class DamagedFileError(OSError):
    """A Parquet file that cannot be read back as written (bad checksum, truncated, not Parquet)."""


def _damaged(path: str | Path, exc: Exception) -> DamagedFileError:
    return DamagedFileError(
        f"{path}: damaged or not a Parquet file ({str(exc).splitlines()[0][:200]}); "
        f"delete it and rerun the job that writes it"
    )


def _guarded(path: str | Path, read):
    """``read()``, a missing file or a damaged one failing with the file's path."""
    if not Path(path).exists():
        raise FileNotFoundError(f"no Parquet file at {path}")
    if Path(path).is_dir():
        raise IsADirectoryError(f"{path} is a directory, not a Parquet file")
    try:
        return read()
    except (OSError, pa.ArrowException) as exc:
        raise _damaged(path, exc) from None


def read_table(path: str | Path, columns: Sequence[str] | None = None) -> pa.Table:
    """The table at ``path`` (optionally some columns), every page's checksum verified. Read through
    ``ParquetFile``, not ``pq.read_table``: the same values and schema, one chunk per column, and no import
    of pyarrow's dataset layer, which imports pandas into every job that reads a shard."""
    cols = list(columns) if columns is not None else None
    return _guarded(path, lambda: pq.ParquetFile(path, page_checksum_verification=True).read(columns=cols))


def schema(path: str | Path) -> pa.Schema:
    """The Arrow schema (with metadata) of the file at ``path``."""
    return _guarded(path, lambda: pq.read_schema(path))


def open_file(path: str | Path) -> pq.ParquetFile:
    """A ``ParquetFile`` whose reads verify page checksums (iterate with :func:`iter_batches`)."""
    return _guarded(path, lambda: pq.ParquetFile(path, page_checksum_verification=True))


def iter_batches(file: pq.ParquetFile, path: str | Path, **kwargs) -> Iterator[pa.RecordBatch]:
    """``file.iter_batches(**kwargs)``, a damaged page failing with the file's path."""
    try:
        yield from file.iter_batches(**kwargs)
    except (OSError, pa.ArrowException) as exc:
        raise _damaged(path, exc) from None


def write_table(table: pa.Table, path: str | Path, **kwargs) -> None:
    pq.write_table(table, path, **WRITE_OPTIONS, **kwargs)


def read_frame(path: str | Path, columns: Sequence[str] | None = None):
    """The table at ``path`` as a polars DataFrame, checksums verified (polars' own reader skips them)."""
    import polars as pl

    return pl.from_arrow(read_table(path, columns))


def write_frame(df, path: str | Path) -> None:
    """A polars DataFrame to ``path`` with page checksums (polars' own writer has none)."""
    write_table(df.to_arrow(), path)


def writer(path: str | Path, schema: pa.Schema) -> pq.ParquetWriter:
    return pq.ParquetWriter(path, schema, **WRITE_OPTIONS)
