"""The job runtime: how a vlaprobe job process starts (its log, glibc's allocator told to keep what it
frees) and its share of the machine for torch (one place that bounds its intra-op threads).

glibc hands every block of 128 KiB or more (a threshold it raises to at most 32 MiB as such blocks are freed)
straight back to the kernel when it is freed, and returns the heap's free top above 128 KiB too. A job that
allocates the same large arrays again and again (EfficientNet-Lite0's activations in every scoring batch,
the frames of every replan) then faults every page of them in afresh, and the kernel zeroes each one. With
blocks up to 32 MiB kept on the heap and its top kept up to 1 GiB, those faults and their system time mostly
go; the arithmetic is the same (``benchmarks/allocator.py`` measures both, outputs compared).
"""

from __future__ import annotations

import ctypes
import logging
import os
import sys
from pathlib import Path

log = logging.getLogger(__name__)

# mallopt's parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 << 20  # glibc's ceiling for it (half its 64 MiB heap); larger blocks are still mapped
TRIM_THRESHOLD = 1 << 30  # the heap's free top kept for reuse, up to this much


def retain_freed_memory(mmap_threshold: int = MMAP_THRESHOLD, trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Serve blocks below ``mmap_threshold`` from the heap and keep up to ``trim_threshold`` of its free top,
    for the rest of this process (glibc's ``mallopt``; the same as its ``MALLOC_MMAP_THRESHOLD_`` and
    ``MALLOC_TRIM_THRESHOLD_`` variables at start-up). Returns False, changing nothing, where the C library
    is not glibc or refuses a value."""
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 (glibc only: musl and macOS have a different mallopt or none)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, mmap_threshold)) and bool(mallopt(M_TRIM_THRESHOLD, trim_threshold))


def start_job(log_file: str | Path | None = None) -> None:
    """What every job process (a workflow script, a CLI command, a pool worker) does first: its log, then the
    allocator (:func:`retain_freed_memory`)."""
    setup_logging(log_file)
    if not retain_freed_memory():
        log.debug("allocator: not glibc, left as it is")


def setup_logging(log_file: str | Path | None = None, level: int = logging.INFO) -> None:
    """Send vlaprobe's log records to ``log_file`` (line-buffered, appended) and stderr."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        handlers.append(logging.FileHandler(log_file, mode="a"))
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S")
    root = logging.getLogger("vlaprobe")
    root.handlers.clear()
    for h in handlers:
        h.setFormatter(fmt)
        root.addHandler(h)
    root.setLevel(level)
    root.propagate = False


def limit_torch_threads(n: int) -> None:
    """Bound torch's intra-op threads to ``n``: through torch itself where it is loaded, else through
    ``OMP_NUM_THREADS``, which torch reads as it loads (the same thread count and kernels either way), so
    that a job that never runs a model never pays the 2 s of importing torch. Unbounded, two torch jobs on
    two cores oversubscribe them and slow each other down many times over."""
    n = max(1, int(n))
    os.environ["OMP_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
