"""What Snakemake's job-rate timespan (``max-jobs-per-timespan``, set in profiles/default) costs: the main
process's CPU, its job-selection passes, and how long it waits at exit after its last job.

Snakemake re-runs job selection one timespan after every scheduling pass that found ready jobs, on a
non-daemon timer thread: a long timespan makes every snakemake process (and every cluster job's own) wait up
to that long at exit; a short one makes the passes more frequent, and their timer chains multiply with every
finished job while jobs queue. Two modes:

    python benchmarks/scheduler.py [--jobs 120] [--sleep 1] [--timespans 1m 10s]
        a synthetic DAG (``--jobs`` independent ``sleep`` jobs and one gather) on 2 cores, once per timespan,
        side by side in one run;
    python benchmarks/scheduler.py --wrap -- <snakemake arguments>
        any snakemake command (e.g. the default run) with the same counters printed at its exit.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import report

REFERENCE = "Snakemake's job-rate timespan before profiles/default set it (1m), on the same synthetic jobs"

SYNTHETIC = """\
rule all:
    input: "done.txt"
rule wait:
    output: "part/{{i}}.txt"
    shell: "sleep {sleep}; echo {{wildcards.i}} > {{output}}"
rule gather:
    input: expand("part/{{i}}.txt", i=range({jobs}))
    output: "done.txt"
    shell: "cat {{input}} > {{output}}"
"""


def wrapped(args: list[str]) -> None:
    """Run snakemake's CLI in this process, counting selection passes; report at exit (after its timers)."""
    import atexit
    import resource

    from snakemake.scheduling import job_scheduler

    calls, last_job = [0], [0.0]
    select, proceed = job_scheduler.JobScheduler.job_selector, job_scheduler.JobScheduler._proceed

    def counted(self, jobs):
        calls[0] += 1
        return select(self, jobs)

    def finished(self, job):
        last_job[0] = time.perf_counter()
        return proceed(self, job)

    job_scheduler.JobScheduler.job_selector = counted
    job_scheduler.JobScheduler._proceed = finished
    t0 = time.perf_counter()

    def at_exit() -> None:
        r, end = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        after = end - last_job[0] if last_job[0] else float("nan")
        sys.stderr.write(
            f"SCHEDULER main_cpu_s={r.ru_utime + r.ru_stime:.2f} selections={calls[0]} "
            f"wall_s={end - t0:.1f} exit_wait_s={after:.1f}\n"
        )
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        result = {
            "mode": "wrap",
            "snakemake_args": args,
            "wall_s": round(end - t0, 1),
            "main_cpu_s": round(r.ru_utime + r.ru_stime, 2),
            "jobs_cpu_s": round(children.ru_utime + children.ru_stime, 1),
            "selections": calls[0],
            "exit_wait_s": round(after, 1),
        }
        report(
            __file__,
            result,
            f"a whole run (snakemake {' '.join(args)}): {result['wall_s'] / 60:.1f} min of wall, "
            f"{(result['main_cpu_s'] + result['jobs_cpu_s']) / 60:.1f} CPU-minutes",
        )

    atexit.register(at_exit)  # atexit runs after the interpreter joined the timer threads
    sys.argv = ["snakemake", *args]
    from snakemake.cli import main

    main()


def synthetic(jobs: int, sleep: float, timespan: str) -> dict[str, str]:
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "Snakefile").write_text(SYNTHETIC.format(jobs=jobs, sleep=sleep))
        res = subprocess.run(
            [
                sys.executable,
                __file__,
                "--wrap",
                "--",
                "all",
                "--cores",
                "2",
                "--quiet",
                "progress",
                "rules",
                "--scheduler",
                "greedy",
                "--max-jobs-per-timespan",
                f"1000/{timespan}",
            ],
            cwd=tmp,
            capture_output=True,
            text=True,
        )
        line = [ln for ln in res.stderr.splitlines() if ln.startswith("SCHEDULER ")]
        if res.returncode or not line:
            raise SystemExit(f"snakemake failed at 1000/{timespan}:\n{res.stderr[-2000:]}")
        return dict(re.findall(r"(\w+)=(\S+)", line[0]))


def main() -> None:
    if "--wrap" in sys.argv:
        rest = sys.argv[sys.argv.index("--wrap") + 1 :]
        wrapped(rest[1:] if rest[:1] == ["--"] else rest)
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=120)
    ap.add_argument("--sleep", type=float, default=1.0)
    ap.add_argument("--timespans", nargs="+", default=["1m", "10s"])
    a = ap.parse_args()
    print(f"{a.jobs} jobs of sleep {a.sleep} s on 2 cores (work: {a.jobs * a.sleep / 2:.0f} s of wall)")
    print(f"{'timespan':>9} {'wall_s':>7} {'exit_wait_s':>12} {'main_cpu_s':>11} {'selections':>11}")
    rows = {}
    for span in a.timespans:
        r = rows[span] = synthetic(a.jobs, a.sleep, span)
        print(
            f"{span:>9} {r['wall_s']:>7} {r['exit_wait_s']:>12} {r['main_cpu_s']:>11} {r['selections']:>11}"
        )
    report(
        __file__,
        {"mode": "synthetic", "jobs": a.jobs, "sleep_s": a.sleep, "timespans": rows},
        ", ".join(
            f"timespan {s}: {r['wall_s']} s of wall, {r['exit_wait_s']} s waiting at exit"
            for s, r in rows.items()
        ),
    )


if __name__ == "__main__":
    main()
