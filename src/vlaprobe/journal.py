"""Durable per-episode journals: a job that dies loses at most the episode it was running.

Snakemake deletes the declared outputs of a job that did not finish, so a resumable job keeps its journal
beside (not inside) its output: ``<output>.journal/``, one Parquet file per finished episode, written to a
temporary name and renamed atomically. A fingerprint of the job's settings guards against resuming a
journal that another configuration wrote (such a journal is refused, never deleted), and a lock against two
runs writing one output. ``finalize`` writes the declared output the same atomic way and removes the journal.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Iterator

import pyarrow as pa

from . import parquet
from .atomic import atomic_outputs


def _atomic_write(table: pa.Table, path: Path) -> None:
    with atomic_outputs({"out": path}) as tmp:
        parquet.write_table(table, tmp["out"])


class JournalError(RuntimeError):
    """A journal this run must not touch: written under other settings, or being written by another run."""


class EpisodeJournal:
    """Finished episodes of one job, keyed by episode index.

    A journal belongs to one fingerprint: a run with other settings refuses it (and says how to clear it)
    rather than deleting another run's finished episodes. An exclusive lock (``flock``, released when the
    process dies, so a killed job resumes) makes a second writer of the same output fail at once.
    """

    def __init__(self, output: str | Path, fingerprint: str):
        self.output = Path(output)
        self.dir = self.output.with_name(self.output.name + ".journal")
        self.fingerprint = fingerprint
        stamp = self.dir / "fingerprint.json"
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock = self._acquire()
        old = json.loads(stamp.read_text()).get("fingerprint") if stamp.exists() else None
        if old is not None and old != fingerprint:
            self._release()
            raise JournalError(f"{self.dir} holds finished episodes of other settings (fingerprint {old}, this job "
                               f"{fingerprint}); remove it to start over: rm -r {self.dir}")
        stamp.write_text(json.dumps({"fingerprint": fingerprint}))

    def _acquire(self):
        import fcntl

        fd = open(self.dir / "lock", "a+")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fd.close()
            raise JournalError(f"another run is writing {self.output} (its journal {self.dir} is locked)") from None
        return fd

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.close()  # closing the file drops the flock
            self._lock = None

    def _path(self, index: int) -> Path:
        return self.dir / f"episode_{index:06d}.parquet"

    def done(self) -> set[int]:
        """Indices of the episodes already journaled."""
        return {int(p.stem.split("_")[1]) for p in self.dir.glob("episode_*.parquet")}

    def write(self, index: int, table: pa.Table) -> None:
        _atomic_write(table, self._path(index))

    def tables(self) -> Iterator[pa.Table]:
        for i in sorted(self.done()):
            yield parquet.read_table(self._path(i))

    def finalize(self, schema: pa.Schema) -> int:
        """Write all journaled episodes, in index order, to the output; returns the number of rows."""
        self.output.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.output.with_name(f".{self.output.name}.tmp-{os.getpid()}")
        rows = 0
        with parquet.writer(tmp, schema) as writer:
            for table in self.tables():
                writer.write_table(table.cast(schema), row_group_size=max(table.num_rows, 1))
                rows += table.num_rows
        os.replace(tmp, self.output)
        shutil.rmtree(self.dir)
        self._release()
        return rows
