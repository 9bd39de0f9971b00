"""Linear probes on frozen features: seeded demo/task splits and standardized ridge with grouped CV."""

from .job import load_probe, load_probe_data, probe_identity, run_probe, save_probe
from .metrics import probe_metrics, r2
from .ridge import DEFAULT_ALPHAS, ProbeInputError, RidgeProbe, group_folds
from .splits import SPLITS, held_out_mask, n_held_out, split_groups

__all__ = [
    "probe_identity",
    "save_probe",
    "DEFAULT_ALPHAS",
    "ProbeInputError",
    "RidgeProbe",
    "SPLITS",
    "group_folds",
    "load_probe",
    "load_probe_data",
    "probe_metrics",
    "r2",
    "run_probe",
    "split_groups",
    "held_out_mask",
    "n_held_out",
]
