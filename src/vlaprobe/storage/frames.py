"""Frame images as rollout tables store them: lossless PNG cells, in the policy's image convention.

A bottom-level module (it imports nothing of vlaprobe), so that feature extraction, online scoring and
rollouts share one codec without any of them loading the others.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

IMAGE_CONVENTION = "openpi/LeRobot LIBERO: MuJoCo's bottom-up buffer rotated 180 degrees (raw[::-1, ::-1])"


def encode_png(image: np.ndarray) -> bytes:
    """Lossless PNG bytes of an HxWx3 uint8 image (fast compression; deterministic)."""
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


class FrameImageError(ValueError):
    """An image cell that is not a valid PNG."""


def decode_png(data: bytes) -> np.ndarray:
    """The HxWx3 uint8 image of a PNG cell of a rollout table."""
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def decode_images(frames, column: str = "image") -> list[np.ndarray]:
    """Every PNG cell of ``column`` of a frame table (pyarrow), a broken one failing with its row's
    episode and step."""
    out = []
    for row, data in enumerate(frames.column(column).to_pylist()):
        try:
            out.append(decode_png(data))
        except (OSError, ValueError, SyntaxError, TypeError) as exc:
            where = (
                f"episode {frames.column('episode_id')[row].as_py()}, t = {frames.column('t')[row].as_py()}"
                if {"episode_id", "t"} <= set(frames.column_names)
                else f"row {row}"
            )
            raise FrameImageError(f"column {column!r}, {where}: not a valid PNG ({exc})") from None
    return out
