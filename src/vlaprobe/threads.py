"""A job's share of the machine for torch: one place that bounds its intra-op threads."""

from __future__ import annotations

import os
import sys


def limit_torch_threads(n: int) -> None:
    """Bound torch's intra-op threads to ``n``: through torch itself where it is loaded, else through
    ``OMP_NUM_THREADS``, which torch reads as it loads (the same thread count and kernels either way), so
    that a job that never runs a model never pays the 2 s of importing torch. Unbounded, two torch jobs on
    two cores oversubscribe them and slow each other down many times over."""
    n = max(1, int(n))
    os.environ["OMP_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
