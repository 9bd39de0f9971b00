"""The probe as an online scorer: a probe's own backbone and layer on candidate observations."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pyarrow as pa

from ..backbones import make_backbone
from ..probes import load_probe
from ..storage.frames import encode_png
from ..storage.identity import config_sha

# Observation fields a backbone can read online (plus ``image_<camera>`` for further cameras); progress and
# time-to-go need the episode's length.
ONLINE_COLUMNS = {"image", "proprio", "object_state", "instruction", "suite", "task"}


def online_column(column: str) -> bool:
    return column in ONLINE_COLUMNS or column.startswith("image_")


def observation_frames(
    columns, observations: list[dict[str, Any]], camera: str, constants: dict[str, str]
) -> pa.Table:
    """Observations as rollout-style frame rows with the given columns (PNG images, float32 lists)."""
    cols: dict[str, Any] = {}
    for c in columns:
        if c == "image" or c.startswith("image_"):
            cam = camera if c == "image" else c[len("image_") :]
            cols[c] = pa.array([encode_png(o["images"][cam]) for o in observations], pa.binary())
        elif c in ("proprio", "object_state"):
            cols[c] = pa.array([np.asarray(o[c], np.float32) for o in observations], pa.list_(pa.float32()))
        else:
            cols[c] = pa.array([constants[c]] * len(observations), pa.string())
    return pa.table(cols)


class ProbeScorer:
    """Scores observations with a fitted probe on the features of ``backbone`` (a config entry) at ``layer``.

    Candidate images go through the same PNG round trip as rollout frames (lossless), so an observation
    scores exactly as the same frame would offline. ``embeddings``: the suite's stored instruction
    embeddings (``features.run_instruction_embeddings``) for a backbone that embeds the instruction, read
    instead of loading its sentence encoder where they were computed at its settings.
    """

    def __init__(
        self,
        backbone: dict[str, Any],
        layer: str,
        probe_path: str,
        suite: str,
        task: str,
        instruction: str,
        camera: str = "agentview",
        threads: int = 1,
        embeddings: str | None = None,
    ):
        self.backbone = make_backbone(backbone)
        unknown = [c for c in self.backbone.columns if not online_column(c)]
        if unknown:
            raise ValueError(
                f"backbone {self.backbone.spec.name!r} reads {sorted(unknown)}, which an online "
                f"observation does not have; choose another probe for selection"
            )
        if layer not in self.backbone.layers:
            raise ValueError(
                f"backbone {self.backbone.spec.name!r} has no layer {layer!r}: {self.backbone.layers}"
            )
        if hasattr(self.backbone, "set_threads"):
            self.backbone.set_threads(threads)
        if embeddings:
            from ..features import preload_instruction_embeddings

            preload_instruction_embeddings(self.backbone, embeddings, threads)
        # a probe of another backbone or layer is refused whatever its width (its identity record)
        self.layer, self.probe = (
            layer,
            load_probe(probe_path, {"backbone": self.backbone.spec.name, "layer": layer}),
        )
        self.probe_path = str(probe_path)
        self.suite, self.task, self.instruction, self.camera = suite, task, instruction, camera

    @property
    def identity(self) -> dict[str, Any]:
        """What scored: the probe's identity record (its file where it has none) and the backbone it reads."""
        record = self.probe.identity or {
            "path": self.probe_path,
            "backbone": self.backbone.spec.name,
            "layer": self.layer,
        }
        return {**record, "sha": config_sha(record)}

    def frames(self, observations: list[dict[str, Any]]) -> pa.Table:
        return observation_frames(
            self.backbone.columns,
            observations,
            self.camera,
            {"instruction": self.instruction, "suite": self.suite, "task": self.task},
        )

    def score(self, observations: list[dict[str, Any]]) -> tuple[np.ndarray, dict[str, float]]:
        """Probe scores of the observations (one batched extraction) and the time spent on each part."""
        return self.score_frames(self.frames(observations))

    def score_frames(self, frames: pa.Table) -> tuple[np.ndarray, dict[str, float]]:
        """``score`` of observations already in frame rows (stored branch ends, for one)."""
        t0 = time.perf_counter()
        feats = self.backbone.extract(frames)[self.layer]
        if feats.shape[1] != self.probe.n_features_in_:
            raise ValueError(
                f"{self.probe_path}: a probe of {self.probe.n_features_in_} features, but backbone "
                f"{self.backbone.spec.name!r} layer {self.layer!r} gives {feats.shape[1]}: not its probe"
            )
        t1 = time.perf_counter()
        scores = self.probe.predict(feats)
        return scores, {"features_s": t1 - t0, "scoring_s": time.perf_counter() - t1}
