"""What a short job's Arrow conversions cost in a fresh process: pyarrow's own converters (``to_numpy``,
``pa.array``, which import pandas on first use) against ``vlaprobe.storage.arrow`` (the same arrays through their
buffers), side by side in interleaved rounds, with the results compared.

Each round starts one fresh Python per converter. Both read one rollout shard's label columns (what
``contracts.check_rollout_table`` converts), build a probe-prediction table (strings, floats) and a
feature column from a float32 matrix, and write it to Parquet; the timed part is everything after
``import pyarrow, numpy`` (so the conversions and whatever they import), and the two Parquet files must
be byte-identical.

    python benchmarks/arrow_conversions.py [--rollout <a rollout shard>] [--rounds 7]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import sys, time, json
import numpy as np, pyarrow as pa, pyarrow.parquet as pq
t0 = time.perf_counter()
mode, rollout, out = sys.argv[1:4]
if mode == "vlaprobe":
    from vlaprobe.storage import arrow
    to_numpy, array = arrow.to_numpy, arrow.array
else:
    to_numpy, array = (lambda c: c.to_numpy(zero_copy_only=False)), (lambda v, t=None: pa.array(v, type=t))
table = pq.ParquetFile(rollout).read(columns=["episode_id", "t", "T", "success", "value_mc", "progress"])
cols = {c: to_numpy(table.column(c)) for c in table.column_names}
n = len(cols["t"])
rng = np.random.default_rng(0)
feats = rng.standard_normal((n, 64)).astype(np.float32)
pred = pa.table({
    "episode_id": table.column("episode_id"), "t": table.column("t"),
    "role": array(np.where(cols["t"] % 5 == 0, "test", "train")), "label": array(cols["value_mc"]),
    "score": array(cols["progress"] * 0.5),
    "feature": pa.FixedSizeListArray.from_arrays(array(feats.reshape(-1), pa.float32()), 64),
    "swap": array(["put the bowl on the plate"] * n, pa.string()),
})
pq.write_table(pred, out, compression="zstd")
print(json.dumps({"s": time.perf_counter() - t0, "pandas": "pandas" in sys.modules}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollout", default="results/rollouts/libero_goal/turn_on_the_stove/block0.parquet")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    if not Path(args.rollout).exists():
        sys.exit(f"no rollout shard at {args.rollout}: run the default workflow first, or pass --rollout")
    times: dict[str, list[float]] = {"pyarrow": [], "vlaprobe": []}
    pandas: dict[str, bool] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            for mode in times:
                res = subprocess.run(
                    [sys.executable, "-c", CHILD, mode, args.rollout, f"{tmp}/{mode}.parquet"],
                    check=True,
                    capture_output=True,
                    text=True,
                )
                r = json.loads(res.stdout.strip().splitlines()[-1])
                times[mode].append(r["s"])
                pandas[mode] = r["pandas"]
        same = Path(f"{tmp}/pyarrow.parquet").read_bytes() == Path(f"{tmp}/vlaprobe.parquet").read_bytes()
    med = {m: statistics.median(v) for m, v in times.items()}
    print(
        json.dumps(
            {
                "rollout": args.rollout,
                "rounds": args.rounds,
                "median_s": {m: round(v, 3) for m, v in med.items()},
                "range_s": {m: [round(min(v), 3), round(max(v), 3)] for m, v in times.items()},
                "saved_s_per_job": round(med["pyarrow"] - med["vlaprobe"], 3),
                "speedup": round(med["pyarrow"] / med["vlaprobe"], 2),
                "imports_pandas": pandas,
                "parquet_identical": same,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
