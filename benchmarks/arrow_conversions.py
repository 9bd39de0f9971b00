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
import sys
import tempfile
from pathlib import Path

from harness import fresh, interleaved, median, report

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

REFERENCE = "pyarrow's own converters (`pa.array`, `to_numpy`), which import pandas"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollout", default="results/rollouts/libero_goal/turn_on_the_stove/block0.parquet")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    if not Path(args.rollout).exists():
        sys.exit(f"no rollout shard at {args.rollout}: run the default workflow first, or pass --rollout")
    with tempfile.TemporaryDirectory() as tmp:
        runs = interleaved(
            {
                m: (lambda r, m=m: fresh(CHILD, m, args.rollout, f"{tmp}/{m}.parquet"))
                for m in ("pyarrow", "vlaprobe")
            },
            args.rounds,
        )
        same = Path(f"{tmp}/pyarrow.parquet").read_bytes() == Path(f"{tmp}/vlaprobe.parquet").read_bytes()
    times = {m: [r["s"] for r in v] for m, v in runs.items()}
    pandas = {m: v[-1]["pandas"] for m, v in runs.items()}
    med = {m: median(v) for m, v in times.items()}
    result = {
        "rollout": args.rollout,
        "rounds": args.rounds,
        "median_s": {m: round(v, 3) for m, v in med.items()},
        "range_s": {m: [round(min(v), 3), round(max(v), 3)] for m, v in times.items()},
        "saved_s_per_job": round(med["pyarrow"] - med["vlaprobe"], 3),
        "speedup": round(med["pyarrow"] / med["vlaprobe"], 2),
        "imports_pandas": pandas,
        "parquet_identical": same,
    }
    report(
        __file__,
        result,
        f"vlaprobe.storage.arrow {med['vlaprobe']:.3f} s against pyarrow's converters {med['pyarrow']:.3f} s in a "
        f"fresh process ({result['speedup']}x); Parquet identical: {same}",
    )


if __name__ == "__main__":
    main()
