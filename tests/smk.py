"""Helpers for tests that run the Snakemake workflow as a user does (a subprocess per command)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def smk_command(root: Path, workdir: Path, *args: str) -> list[str]:
    """``snakemake -s ROOT/Snakefile --directory WORKDIR ARGS`` as an argument list (run it from ROOT)."""
    return [*SNAKEMAKE, "-s", str(root / "Snakefile"), "--directory", str(workdir), *args]


def smk(
    root: Path,
    workdir: Path,
    *args: str,
    check: bool = True,
    timeout: float | None = None,
    env: dict | None = None,
) -> subprocess.CompletedProcess:
    """Run :func:`smk_command`, failing with its output tail unless ``check`` is off."""
    res = subprocess.run(
        smk_command(root, workdir, *args),
        capture_output=True,
        text=True,
        cwd=root,
        env=env or dict(os.environ),
        timeout=timeout,
    )
    if check and res.returncode != 0:
        raise AssertionError(
            f"snakemake {' '.join(args)} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
        )
    return res


def planned_jobs(dry_run: str) -> dict[str, int]:
    """Rule -> job count from the job stats table of a dry run."""
    counts, in_table = {}, False
    for line in dry_run.splitlines():
        parts = line.split()
        if parts[:2] == ["job", "count"]:
            in_table = True
        elif in_table and len(parts) == 2 and parts[1].isdigit() and parts[0] != "total":
            counts[parts[0]] = int(parts[1])
        elif in_table and parts[:1] == ["total"]:
            break
    return counts
