"""What page checksums cost: reading a rollout shard's feature-job columns with CRC verification against
without, and writing the shard with checksums against without, each next to one EfficientNet feature job
on the same shard (the work the verification protects). Best of ``--repeats`` per measurement.

    python benchmarks/parquet_checksums.py --rollout <a rollout shard, e.g. results/rollouts/.../block0.parquet>
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
from harness import report

from vlaprobe.features import run_feature_shard

REFERENCE = "reading and writing the same shard without page checksums, beside one feature job"


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rollout", required=True)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cols = ["episode_id", "t", "image"]  # what an image backbone's feature job reads
    table = pq.read_table(args.rollout)
    with tempfile.TemporaryDirectory() as tmp:
        plain, checked = Path(tmp) / "plain.parquet", Path(tmp) / "checked.parquet"
        write_plain = best(lambda: pq.write_table(table, plain, compression="zstd"), args.repeats)
        write_checked = best(
            lambda: pq.write_table(table, checked, compression="zstd", write_page_checksum=True), args.repeats
        )
        read_plain = best(lambda: pq.read_table(checked, columns=cols), args.repeats)
        read_checked = best(
            lambda: pq.read_table(checked, columns=cols, page_checksum_verification=True), args.repeats
        )
        out = str(Path(tmp) / "eff.parquet")
        entry = {"name": "eff", "kind": "efficientnet_lite0", "layers": ["head"]}
        run_feature_shard(
            entry, args.rollout, {"head": out}, batch_size=32, threads=2
        )  # warm: weights loaded
        job = best(lambda: run_feature_shard(entry, args.rollout, {"head": out}, batch_size=32, threads=2), 2)
    result = {
        "frames": table.num_rows,
        "feature_job_s": round(job, 3),
        "read_s": {"plain": round(read_plain, 4), "verified": round(read_checked, 4)},
        "write_s": {"plain": round(write_plain, 4), "checksummed": round(write_checked, 4)},
        "verification_share_of_feature_job": round((read_checked - read_plain) / job, 5),
        "checksum_write_share_of_feature_job": round((write_checked - write_plain) / job, 5),
    }
    report(
        __file__,
        result,
        f"verifying checksums costs {100 * result['verification_share_of_feature_job']:.2f}% of a feature job, "
        f"writing them {100 * result['checksum_write_share_of_feature_job']:.2f}%",
    )


if __name__ == "__main__":
    main()
