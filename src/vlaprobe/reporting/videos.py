"""Rollout videos: per task, a held-out success beside a held-out failure, with the step, the outcome, the
primary probe's value and the Monte-Carlo target drawn under each frame (a task the probe's split trains on
entirely shows training episodes, marked "(train)").

Encoded as H.264 MP4 through PyAV (FFmpeg's encoder); the numbers drawn are also in the container's
``comment`` tag as JSON (episode ids, outcomes, per-frame scores and targets), so a reader can check the
picture against the prediction file it came from.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
from PIL import Image, ImageDraw

from ..storage import parquet
from ..storage.frames import decode_png

BAND = 24  # px of text under each frame
GREEN, RED = (40, 160, 60), (200, 50, 40)


def pick_episodes(predictions: pl.DataFrame, task: str, seed: int = 0) -> dict[str, str]:
    """One held-out (test-role) episode of ``task`` per outcome, a seeded choice: {"success": id, "failure": id},
    an outcome with no episode left out. A task the split trains on entirely (a task split) falls back to its
    training episodes. Success is read from the MC target (positive at the end)."""
    rows = predictions.filter(pl.col("task") == task)
    test = rows.filter(pl.col("role") == "test")
    test = test if test.height else rows
    ends = (
        test.group_by("episode_id")
        .agg(pl.col("label").sort_by("t").last().gt(0).alias("success"))
        .sort("episode_id")
    )
    rng = np.random.default_rng([seed, sum(task.encode())])
    out = {}
    for name, won in (("success", True), ("failure", False)):
        ids = ends.filter(pl.col("success") == won)["episode_id"].to_list()
        if ids:
            out[name] = ids[int(rng.integers(len(ids)))]
    return out


def _panel(image: np.ndarray, lines: list[str], colour: tuple[int, int, int]) -> Image.Image:
    h, w = image.shape[:2]
    panel = Image.new("RGB", (w, h + BAND), (255, 255, 255))
    panel.paste(Image.fromarray(image), (0, 0))
    draw = ImageDraw.Draw(panel)
    draw.rectangle([0, h, w - 1, h + BAND - 1], outline=colour, width=2)
    for i, line in enumerate(lines):
        draw.text((3, h + 1 + 11 * i), line, fill=(0, 0, 0))
    return panel


def episode_frames(rollouts: list[str], episode_ids: list[str]) -> dict[str, pl.DataFrame]:
    """Frames (t, T, success, image) of the given episodes, read from the rollout shards that hold them."""
    want, out = set(episode_ids), {}
    for path in rollouts:
        df = parquet.read_frame(path, columns=["episode_id", "t", "T", "success", "image"])
        for (eid,), ep in df.filter(pl.col("episode_id").is_in(want)).group_by("episode_id"):
            out[eid] = ep.sort("t")
    missing = want - set(out)
    if missing:
        raise ValueError(
            f"episodes {sorted(missing)} are in the predictions but in none of the rollout shards"
        )
    return out


def write_task_video(
    task: str, rollouts: list[str], predictions: str, out: str | Path, fps: int = 20, seed: int = 0
) -> dict:
    """The MP4 of ``task`` at ``out``: its chosen success and failure side by side (the shorter one holds its
    last frame); returns what it drew (also in the file's ``comment`` tag)."""
    import av

    from ..storage.atomic import atomic_outputs

    preds = parquet.read_frame(predictions)
    chosen = pick_episodes(preds, task, seed)
    if not chosen:
        raise ValueError(f"{predictions}: no held-out episode of task {task!r}")
    frames = episode_frames(rollouts, list(chosen.values()))
    drawn = {}
    for name, eid in chosen.items():
        p = preds.filter(pl.col("episode_id") == eid).sort("t")
        ep = frames[eid]
        if p["t"].to_list() != ep["t"].to_list():
            raise ValueError(f"{predictions}: episode {eid} has predictions for other steps than its frames")
        drawn[name] = {
            "episode_id": eid,
            "role": p["role"][0],
            "success": bool(ep["success"][0]),
            "T": int(ep["T"][0]),
            "score": [round(float(v), 4) for v in p["score"]],
            "label": [round(float(v), 4) for v in p["label"]],
        }
    meta = {"task": task, "fps": fps, "episodes": drawn}
    n = max(d["T"] for d in drawn.values())
    images = {name: [decode_png(b) for b in frames[d["episode_id"]]["image"]] for name, d in drawn.items()}
    with atomic_outputs({"out": out}) as tmp:
        with av.open(str(tmp["out"]), "w", format="mp4") as container:
            container.metadata["comment"] = json.dumps(meta, separators=(",", ":"))
            stream = None
            for i in range(n):
                panels = []
                for name, d in drawn.items():
                    t = min(i, d["T"] - 1)
                    outcome = ("success" if d["success"] else "failure") + (
                        " (train)" if d["role"] == "train" else ""
                    )
                    panels.append(
                        _panel(
                            images[name][t],
                            [
                                f"t {t}/{d['T']}  {outcome}",
                                f"value {d['score'][t]:.2f}  MC {d['label'][t]:.2f}",
                            ],
                            GREEN if d["success"] else RED,
                        )
                    )
                # H.264's 4:2:0 frames have even sides: an odd image size is padded white by one pixel
                size = (sum(p.width for p in panels), panels[0].height)
                frame = Image.new("RGB", tuple(v + v % 2 for v in size), (255, 255, 255))
                x = 0
                for p in panels:
                    frame.paste(p, (x, 0))
                    x += p.width
                if stream is None:
                    stream = container.add_stream("libx264", rate=fps)
                    stream.width, stream.height = frame.width, frame.height
                    stream.pix_fmt = "yuv420p"
                    stream.options = {"crf": "28", "preset": "veryfast"}
                for packet in stream.encode(av.VideoFrame.from_image(frame)):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
    return meta


def read_video_meta(path: str | Path) -> dict:
    """What a rollout video drew (its ``comment`` tag) and how many frames it has."""
    import av

    with av.open(str(path)) as container:
        meta = json.loads(container.metadata["comment"])
        meta["frames"] = sum(1 for _ in container.decode(video=0))
    return meta
