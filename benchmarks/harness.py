"""The benchmarks' shared harness: interleaved rounds, fresh-process runs, medians, and each result written
as JSON with its provenance (date, commit, host), from which the index (benchmarks/README.md) is generated.

A benchmark is a script here whose docstring's first sentence is its question and whose docstring holds its
command line (``python benchmarks/<name>.py ...``); it names the reference it is compared against in
``REFERENCE`` and ends with ``report(...)``. ``python benchmarks/harness.py`` rewrites the index from the
scripts and their last results (``benchmarks/results/<name>.json``); a test checks the index is current.

    python benchmarks/harness.py            # rewrite benchmarks/README.md
"""

from __future__ import annotations

import ast
import datetime as dt
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
INDEX = HERE / "README.md"


def interleaved(
    cases: dict[str, Callable[[int], Any]], rounds: int, alternate: bool = False
) -> dict[str, list[Any]]:
    """Each case once per round (called with the round's index), the cases taking turns within a round, so
    that whatever load the machine carries falls on all of them alike (``alternate``: in reverse order every
    other round, so that neither always runs first); every case's results in round order."""
    out: dict[str, list[Any]] = {name: [] for name in cases}
    for r in range(rounds):
        order = list(cases)[::-1] if alternate and r % 2 else list(cases)
        for name in order:
            out[name].append(cases[name](r))
    return out


def timed(run: Callable[[int], Any]) -> Callable[[int], float]:
    """``run`` as a case that returns its wall seconds."""

    def case(r: int) -> float:
        t0 = time.perf_counter()
        run(r)
        return time.perf_counter() - t0

    return case


def fresh(code: str, *args: str, env: dict[str, str] | None = None, timeout: float = 1800) -> dict[str, Any]:
    """Python ``code`` in a fresh interpreter (nothing imported, no warm cache of this process): the last line
    it prints parsed as JSON, with its wall seconds and the child's user and system CPU seconds."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=timeout,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode:
        raise RuntimeError(f"fresh process failed ({res.returncode}):\n{res.stderr[-3000:]}")
    lines = [line for line in res.stdout.splitlines() if line.strip()]
    out = json.loads(lines[-1]) if lines else {}
    return {
        **(out if isinstance(out, dict) else {"out": out}),
        "wall_s": wall,
        "user_s": after.ru_utime - before.ru_utime,
        "system_s": after.ru_stime - before.ru_stime,
    }


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values))


def ratio(num: float, den: float, digits: int = 2) -> float:
    return round(num / den, digits) if den else float("nan")


def provenance() -> dict[str, Any]:
    """Where a measurement was made: the date (UTC), the checkout's commit, the host, its CPU and cores."""

    def git(*a: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", str(HERE), *a], capture_output=True, text=True, timeout=20)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    commit = git("rev-parse", "--short=12", "HEAD") or "unknown"
    if git("status", "--porcelain", "--untracked-files=no"):
        commit += " (with uncommitted changes)"
    cpu = platform.processor() or ""
    try:
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        pass
    return {
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit,
        "host": platform.node(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
    }


def report(script: str, result: dict[str, Any], headline: str, results: Path = RESULTS) -> Path:
    """Print ``result`` and write it, with ``headline`` (the one line the index shows) and its provenance,
    to ``benchmarks/results/<script name>.json``."""
    name = Path(script).stem
    record = {"benchmark": name, "headline": headline, "provenance": provenance(), "result": result}
    print(json.dumps(result, indent=1, default=str))
    print(f"{name}: {headline}")
    results.mkdir(parents=True, exist_ok=True)
    path = results / f"{name}.json"
    path.write_text(json.dumps(record, indent=1, default=str) + "\n")
    return path


# The index -------------------------------------------------------------------------------------------------


def describe(script: Path) -> dict[str, str]:
    """A benchmark's question (its docstring's first sentence), command (the docstring's first line that runs
    it) and reference (its ``REFERENCE``)."""
    tree = ast.parse(script.read_text())
    doc = ast.get_docstring(tree) or ""
    paragraph = " ".join(doc.split("\n\n")[0].split())
    question = paragraph.split(". ")[0].rstrip(".") + "."
    command = next(
        (ln.strip() for ln in doc.splitlines() if ln.strip().startswith(("python ", "MUJOCO_GL"))), ""
    )
    reference = next(
        (
            n.value.value
            for n in tree.body
            if isinstance(n, ast.Assign)
            and any(isinstance(t, ast.Name) and t.id == "REFERENCE" for t in n.targets)
            and isinstance(n.value, ast.Constant)
        ),
        "",
    )
    return {"question": question, "command": command, "reference": reference}


def benchmarks() -> list[Path]:
    return sorted(p for p in HERE.glob("*.py") if p.name != "harness.py")


def index() -> str:
    """The Markdown index of every benchmark and its last result (``benchmarks/README.md``)."""

    def cell(s: str) -> str:
        return s.replace("|", "\\|")

    lines = [
        "<!-- Generated by `python benchmarks/harness.py` from the scripts and benchmarks/results/*.json: do not "
        "edit by hand. -->",
        "",
        "Each benchmark answers one question about speed or memory, measured side by side with its reference in "
        "one run (interleaved rounds, fresh processes where a job's start is part of the cost, medians), and "
        "writes its result as JSON under `benchmarks/results/` with the date, commit and host it was measured "
        "on. The figures below are those files' headlines; nothing else in the project repeats them. Run one "
        "with the command shown (from the repository root, in the project's environment), then `python "
        "benchmarks/harness.py` to refresh this index.",
        "",
        "| benchmark | question | command | reference | last result | measured |",
        "|---|---|---|---|---|---|",
    ]
    for script in benchmarks():
        d = describe(script)
        res = RESULTS / f"{script.stem}.json"
        if res.exists():
            r = json.loads(res.read_text())
            p = r["provenance"]
            last, when = r["headline"], f"{p['date']}, {p['commit']}, {p['host']}"
        else:
            last, when = "not yet measured with the harness", "–"
        lines.append(
            f"| `{script.stem}` | {cell(d['question'])} | `{cell(d['command'])}` | {cell(d['reference'])} | "
            f"{cell(last)} | {cell(when)} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    INDEX.write_text(index())
    print(f"wrote {INDEX}")
