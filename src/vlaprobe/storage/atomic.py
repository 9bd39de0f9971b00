"""Atomic outputs: a job's declared files appear complete and together, or not at all (no half-written
Parquet for a later job or a resumed run to read)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_outputs(outputs: dict[str, str | Path]) -> Iterator[dict[str, Path]]:
    """Temporary paths beside ``outputs`` (key -> path) to write into; on success each is renamed onto its
    output, on failure all are removed: a job's declared outputs appear together or not at all."""
    tmps = {k: Path(p).with_name(f".{Path(p).name}.tmp-{os.getpid()}") for k, p in outputs.items()}
    try:
        for p in outputs.values():
            Path(p).parent.mkdir(parents=True, exist_ok=True)
        yield tmps
        for k, p in outputs.items():
            os.replace(tmps[k], p)
    finally:
        for t in tmps.values():
            t.unlink(missing_ok=True)
