"""Linear probes on frozen features: seeded demo/task splits and standardized ridge with grouped CV."""

from .job import load_probe, load_probe_data, run_probe
from .metrics import probe_metrics, r2
from .ridge import DEFAULT_ALPHAS, ProbeInputError, RidgeProbe, group_folds
from .splits import SPLITS, split_groups, held_out_mask

__all__ = ["DEFAULT_ALPHAS", "ProbeInputError", "RidgeProbe", "SPLITS", "group_folds", "load_probe",
           "load_probe_data", "probe_metrics", "r2", "run_probe", "split_groups", "held_out_mask"]
