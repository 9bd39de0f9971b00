"""Durable per-episode journals: a job that dies loses at most the episode it was running.

Snakemake deletes the declared outputs of a job that did not finish, so a resumable job keeps its journal
beside (not inside) its output: ``<output>.journal/``, one Parquet file per finished episode, written to a
temporary name and renamed atomically. A fingerprint of the job's settings guards against resuming a
journal that another configuration wrote. ``finalize`` writes the declared output the same atomic way and
removes the journal.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Iterator

import pyarrow as pa
import pyarrow.parquet as pq

from .atomic import atomic_outputs


def _atomic_write(table: pa.Table, path: Path) -> None:
    with atomic_outputs({"out": path}) as tmp:
        pq.write_table(table, tmp["out"], compression="zstd")


class EpisodeJournal:
    """Finished episodes of one job, keyed by episode index."""

    def __init__(self, output: str | Path, fingerprint: str):
        self.output = Path(output)
        self.dir = self.output.with_name(self.output.name + ".journal")
        self.fingerprint = fingerprint
        stamp = self.dir / "fingerprint.json"
        if self.dir.exists():
            old = json.loads(stamp.read_text()).get("fingerprint") if stamp.exists() else None
            if old != fingerprint:
                shutil.rmtree(self.dir)  # written under other settings: not ours to resume
        self.dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(json.dumps({"fingerprint": fingerprint}))

    def _path(self, index: int) -> Path:
        return self.dir / f"episode_{index:06d}.parquet"

    def done(self) -> set[int]:
        """Indices of the episodes already journaled."""
        return {int(p.stem.split("_")[1]) for p in self.dir.glob("episode_*.parquet")}

    def write(self, index: int, table: pa.Table) -> None:
        _atomic_write(table, self._path(index))

    def tables(self) -> Iterator[pa.Table]:
        for i in sorted(self.done()):
            yield pq.read_table(self._path(i))

    def finalize(self, schema: pa.Schema) -> int:
        """Write all journaled episodes, in index order, to the output; returns the number of rows."""
        self.output.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.output.with_name(f".{self.output.name}.tmp-{os.getpid()}")
        rows = 0
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            for table in self.tables():
                writer.write_table(table.cast(schema), row_group_size=max(table.num_rows, 1))
                rows += table.num_rows
        os.replace(tmp, self.output)
        shutil.rmtree(self.dir)
        return rows
