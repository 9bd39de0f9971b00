"""Feature-job throughput per configured backbone on one rollout shard, and the PNG-decoding share.

For each backbone: frames per second of the real ``run_feature_shard`` at the config's batch size, and for
image backbones the time spent decoding the shard's PNGs alone (measured in the same run), as a share of
the job. For a composite backbone whose parts are configured backbones (``config.composite_parts``), its
job run both ways side by side: encoding everything itself (the reference) and fusing the parts' shards
written just before, with the whole call timed (model loading included) and the two outputs compared.

    python benchmarks/feature_throughput.py --rollout <a rollout shard, e.g. results/rollouts/.../block0.parquet>
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
from harness import report

from vlaprobe.backbones import backbone_threads, make_backbone
from vlaprobe.config import backbone_batch_size, composite_parts, load_config
from vlaprobe.features import run_feature_shard
from vlaprobe.storage.frames import decode_png

REFERENCE = (
    "the PNG decoding every image backbone does first; a fused family against running its encoders again"
)


def fused_from_parts(
    cfg: dict, entry: dict, parts: dict, rollout: str, tmp: Path, direct: dict, threads: int
) -> dict:
    """The composite job both ways, each call timed whole: encoding itself, then from its parts' shards."""
    batch = backbone_batch_size(cfg, entry["name"])
    part_outs = {}
    for role, name in parts.items():
        part = next(b for b in cfg["backbones"] if b["name"] == name)
        part_outs[role] = {la: str(tmp / f"part_{name}_{la}.parquet") for la in make_backbone(part).layers}
        run_feature_shard(part, rollout, part_outs[role], batch_size=batch, threads=threads)
    layers = list(direct)
    timed = {}
    for way, kw in (
        ("encode", {}),
        (
            "fuse",
            {
                "parts": {
                    "image": {la: part_outs["image"][la] for la in layers},
                    "text": next(iter(part_outs["text"].values())),
                }
            },
        ),
    ):
        outs = {la: str(tmp / f"{way}_{entry['name']}_{la}.parquet") for la in layers}
        t0 = time.perf_counter()
        run_feature_shard(entry, rollout, outs, batch_size=batch, threads=threads, **kw)
        timed[way] = (time.perf_counter() - t0, outs)
    same = all(
        pq.read_table(timed["encode"][1][la]).equals(pq.read_table(timed["fuse"][1][la])) for la in layers
    )
    return {
        "encode_s": round(timed["encode"][0], 2),
        "fuse_s": round(timed["fuse"][0], 2),
        "speedup": round(timed["encode"][0] / timed["fuse"][0], 1),
        "bit_identical": same,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="config/config.yaml")
    ap.add_argument("--rollout", required=True)
    args = ap.parse_args()
    cfg = load_config(args.config)
    images = pq.read_table(args.rollout, columns=["image"]).column("image").to_pylist()
    t0 = time.perf_counter()
    for b in images:
        decode_png(b)
    decode_s = time.perf_counter() - t0
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for entry in cfg["backbones"]:
            bb = make_backbone(entry)
            outs = {layer: str(Path(tmp) / f"{entry['name']}_{layer}.parquet") for layer in bb.layers}
            threads = backbone_threads(bb)
            r = run_feature_shard(
                entry, args.rollout, outs, batch_size=backbone_batch_size(cfg, entry["name"]), threads=threads
            )
            row = {
                "backbone": entry["name"],
                "kind": entry["kind"],
                "frames": r["frames"],
                "threads": threads,
                "frames_per_s": r["frames"] / r["wall_s"],
                "batch_size": backbone_batch_size(cfg, entry["name"]),
            }
            if "image" in bb.columns:
                row["png_decode_share"] = decode_s / r["wall_s"]
            parts = composite_parts(cfg, entry["name"])
            if parts:
                row["fused_from_parts"] = fused_from_parts(
                    cfg, entry, parts, args.rollout, Path(tmp), outs, threads
                )
            results.append(row)
    result = {"png_decode_frames_per_s": len(images) / decode_s, "backbones": results}
    report(
        __file__,
        result,
        ", ".join(f"{r['backbone']} {r['frames_per_s']:.0f} frames/s" for r in results)
        + f"; PNG decoding alone {result['png_decode_frames_per_s']:.0f} frames/s",
    )


if __name__ == "__main__":
    main()
