"""Durable per-episode journals: a job that dies loses at most the episode it was running.

Snakemake deletes the declared outputs of a job that did not finish, so a resumable job keeps its journal
beside (not inside) its output: ``<output>.journal/``, one Parquet file per finished episode, written to a
temporary name and renamed atomically. A fingerprint of the job's settings guards against resuming a
journal that another configuration wrote (such a journal is refused, never deleted), and a lock against two
runs writing one output. ``finalize`` writes the declared output the same atomic way and removes the journal.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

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
        try:
            old = json.loads(stamp.read_text()).get("fingerprint") if stamp.exists() else None
        except ValueError:  # a stamp cut short by a kill: only an episode-free journal is re-stamped below
            old = "unreadable"
        if old != fingerprint and self.done():  # finished episodes of other (or unknown) settings
            self.close()
            raise JournalError(
                f"{self.dir} holds finished episodes of other settings (fingerprint {old}, this job "
                f"{fingerprint}); remove it to start over: rm -r {self.dir}"
            )
        if old != fingerprint:  # new, or empty (a job that failed before its first episode): ours now
            with atomic_outputs({"stamp": stamp}) as tmp:
                tmp["stamp"].write_text(json.dumps({"fingerprint": fingerprint}))

    def _acquire(self):
        import fcntl

        fd = open(self.dir / "lock", "a+")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fd.close()
            raise JournalError(
                f"another run is writing {self.output} (its journal {self.dir} is locked)"
            ) from None
        except OSError as exc:  # a file system without flock (some network mounts)
            fd.close()
            raise JournalError(f"cannot lock the journal {self.dir}: {exc}") from None
        return fd

    def close(self) -> None:
        """Release the lock (``finalize`` does; a job that fails calls this so a retry can take it). A journal
        without a finished episode (a job that failed before its first) is removed: no debris."""
        if self._lock is not None:
            if self.dir.is_dir() and not self.done():
                shutil.rmtree(self.dir, ignore_errors=True)
            self._lock.close()  # closing the file drops the flock
            self._lock = None

    def _path(self, index: int) -> Path:
        return self.dir / f"episode_{index:06d}.parquet"

    def done(self) -> set[int]:
        """Indices of the episodes already journaled."""
        return {int(p.stem.split("_")[1]) for p in self.dir.glob("episode_*.parquet")}

    def write(self, index: int, table: pa.Table) -> None:
        _atomic_write(table, self._path(index))

    def read(self, index: int) -> pa.Table:
        """Episode ``index``'s journaled table."""
        return parquet.read_table(self._path(index))

    def tables(self) -> Iterator[pa.Table]:
        for i in sorted(self.done()):
            yield parquet.read_table(self._path(i))

    def finalize(self, schema: pa.Schema) -> int:
        """Write all journaled episodes, in index order, to the output; returns the number of rows."""
        rows = 0
        with atomic_outputs({"out": self.output}) as tmp, parquet.writer(tmp["out"], schema) as writer:
            for table in self.tables():
                writer.write_table(table.cast(schema), row_group_size=max(table.num_rows, 1))
                rows += table.num_rows
        shutil.rmtree(self.dir)
        self.close()
        return rows
