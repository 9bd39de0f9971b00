"""EfficientNet-Lite0 features per frame: the packaged model as shipped (the reference) against
``encoders.for_inference``'s copy (batch norms folded into the convolutions, stride-1 paddings inside them,
ReLU6 in place, channels-last), side by side.

Both read the same decoded frames of one rollout shard in the feature stage's batches, at the job's one
torch thread; the rounds interleave the two so that machine load falls on both alike. Reports the median
ms/frame of each, the speed-up and the largest difference of each layer relative to its largest value.

    python benchmarks/efficientnet_inference.py --rollout results/rollouts/libero_goal/turn_on_the_stove/block0.parquet
        [--frames 256] [--rounds 5] [--batch-size 16]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pyarrow.parquet as pq
from harness import interleaved, median, report

from vlaprobe.config import backbone_batch_size, load_config
from vlaprobe.encoders import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    efficientnet_features,
    for_inference,
    image_tensor,
    packaged_efficientnet,
)
from vlaprobe.runtime import limit_torch_threads
from vlaprobe.storage.frames import decode_images

REFERENCE = "the packaged EfficientNet-Lite0 as shipped (`packaged_efficientnet`)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="config/config.yaml")
    ap.add_argument("--rollout", required=True)
    ap.add_argument("--frames", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--layers", nargs="+", default=["blocks.10", "head"])
    ap.add_argument("--batch-size", type=int, help="frames per forward pass (default: the config's)")
    args = ap.parse_args()
    limit_torch_threads(1)  # the feature jobs' (TorchEncoder.default_threads)
    batch = args.batch_size or backbone_batch_size(load_config(args.config), "efficientnet_lite0")
    frames = pq.read_table(args.rollout, columns=["image"]).slice(0, args.frames)
    x = image_tensor(np.stack(decode_images(frames)), IMAGENET_MEAN, IMAGENET_STD)
    models = {"packaged": packaged_efficientnet(), "for_inference": for_inference(packaged_efficientnet())}

    def run(model) -> tuple[float, dict[str, np.ndarray]]:
        t0 = time.perf_counter()
        parts = [efficientnet_features(model, x[i : i + batch], args.layers) for i in range(0, len(x), batch)]
        return time.perf_counter() - t0, {la: np.concatenate([p[la] for p in parts]) for la in args.layers}

    runs = interleaved({name: (lambda r, m=model: run(m)) for name, model in models.items()}, args.rounds)
    ms = {name: [1000 * s / len(x) for s, _ in v] for name, v in runs.items()}
    out = {name: v[-1][1] for name, v in runs.items()}
    med = {name: median(v) for name, v in ms.items()}
    ref = out["packaged"]
    result = {
        "frames": len(x),
        "batch_size": batch,
        "rounds": args.rounds,
        "ms_per_frame": {name: round(v, 2) for name, v in med.items()},
        "speedup": round(med["packaged"] / med["for_inference"], 2),
        "max_rel_diff": {
            la: float(np.abs(out["for_inference"][la] - ref[la]).max() / np.abs(ref[la]).max())
            for la in args.layers
        },
    }
    report(
        __file__,
        result,
        f"for_inference {med['for_inference']:.2f} ms a frame against {med['packaged']:.2f} packaged at batch "
        f"{batch} ({result['speedup']}x); largest difference {max(result['max_rel_diff'].values()):.1e} of a "
        f"layer's largest value",
    )


if __name__ == "__main__":
    main()
