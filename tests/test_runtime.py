"""A job process's start: its log, and glibc's allocator keeping what it frees (``vlaprobe.runtime``)."""

from __future__ import annotations

import logging
import platform
import re
import subprocess
import sys

import pytest

from vlaprobe.runtime import start_job

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

GLIBC = platform.libc_ver()[0] == "glibc"

# 50 rounds of two 8 MiB arrays allocated, written and freed: the minor page faults they cost
FAULTS = """
import resource, sys
import numpy as np
if sys.argv[1] == "retain":
    from vlaprobe.runtime import retain_freed_memory
    assert retain_freed_memory()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    a, b = np.ones(1 << 20), np.ones(1 << 20)
    del a, b
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    return int(
        subprocess.run(
            [sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, check=True
        ).stdout
    )


@pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's")
def test_retained_allocator_reuses_freed_blocks_instead_of_faulting_them_in_again():
    default, retained = _faults("default"), _faults("retain")
    # glibc's default trims its heap back under them (or maps them afresh): about half an 8 MiB block's
    # 2,048 pages faulted in again every round (49,400-50,000 here)
    assert default > 10 * 2048
    # retained, the heap serves them again after the first round
    assert retained * 10 < default, (default, retained)


def test_start_job_logs_to_the_jobs_file(tmp_path):
    log_file = tmp_path / "logs" / "job.log"
    start_job(log_file)
    logging.getLogger("vlaprobe.test").info("a progress line")
    for h in logging.getLogger("vlaprobe").handlers:
        h.flush()
    assert "INFO vlaprobe.test: a progress line" in log_file.read_text()


def test_every_workflow_script_starts_as_a_job(root):
    """Every script's first call is ``start_job`` on its rule's log, so that each job gets its log and the
    allocator settings; a new script cannot forget them."""
    for script in sorted((root / "workflow" / "scripts").glob("*.py")):
        code = script.read_text()
        assert "from vlaprobe.runtime import start_job" in code, script.name
        first_call = re.search(r"^(\w+)\(", code, re.M)
        assert first_call and first_call[1] == "start_job", script.name
