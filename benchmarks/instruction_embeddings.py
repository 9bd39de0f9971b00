"""Seconds per ``minilm`` feature-shard job: embedding the instruction itself (loading the sentence model, as
every such job did) against reading the suite's stored instruction embeddings (``run_instruction_embeddings``,
one job per suite), side by side in one run, with the two shards compared.

Each job runs in a fresh Python process, as a Snakemake job does, so its imports and model load count; the
rounds interleave the two kinds so that machine load falls on both alike. Reports the median seconds of
each, the speed-up, the embedding job's own seconds, and whether every round's two shards are identical.

    python benchmarks/instruction_embeddings.py --rollout results/rollouts/libero_goal/turn_on_the_stove/block0.parquet
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import pyarrow.parquet as pq
from harness import fresh, interleaved, median, report

JOB = """
import sys
from vlaprobe.features import run_feature_shard
run_feature_shard({"name": "minilm", "kind": "minilm"}, sys.argv[1], {"embedding": sys.argv[2]}, batch_size=16,
                  embeddings=sys.argv[3] or None)
"""
EMBED = """
import sys
from vlaprobe.config import suite_instructions
from vlaprobe.features import run_instruction_embeddings
run_instruction_embeddings({"name": "minilm", "kind": "minilm"}, suite_instructions({"suite": "libero_goal"}),
                           sys.argv[1])
"""


REFERENCE = "a minilm feature job that loads the sentence model and embeds its instructions itself"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollout", required=True, help="a rollout shard of LIBERO-Goal")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        table = str(Path(tmp) / "instructions.parquet")
        embed_s = fresh(EMBED, table)["wall_s"]
        out = lambda how, r: str(Path(tmp) / f"{how}{r}.parquet")  # noqa: E731
        runs = interleaved(
            {
                how: (
                    lambda r, how=how: fresh(JOB, args.rollout, out(how, r), table if how == "stored" else "")
                )
                for how in ("model", "stored")
            },
            args.rounds,
        )
        same = all(
            pq.read_table(out("model", r)).equals(pq.read_table(out("stored", r))) for r in range(args.rounds)
        )
    secs = {how: [r["wall_s"] for r in v] for how, v in runs.items()}
    med = {k: median(v) for k, v in secs.items()}
    result = {
        "rollout": args.rollout,
        "rounds": args.rounds,
        "embedding_job_s": round(embed_s, 2),
        "s_per_job": {k: round(v, 2) for k, v in med.items()},
        "s_per_job_rounds": {k: [round(x, 2) for x in v] for k, v in secs.items()},
        "speedup": round(med["model"] / med["stored"], 1),
        "identical_shards": bool(same),
    }
    report(
        __file__,
        result,
        f"a minilm feature job {med['stored']:.2f} s reading stored embeddings against {med['model']:.2f} s loading "
        f"the model ({result['speedup']}x); shards identical: {same}",
    )


if __name__ == "__main__":
    main()
