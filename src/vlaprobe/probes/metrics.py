"""Held-out metrics of a probe: R², Spearman, RMSE, MAE, and R² per task."""

from __future__ import annotations

import math

import numpy as np


def r2(y: np.ndarray, pred: np.ndarray) -> float:
    """Coefficient of determination (``sklearn.metrics.r2_score``); NaN when ``y`` is constant."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    sst = float(((y - y.mean()) ** 2).sum())
    return float("nan") if sst == 0 else 1.0 - float(((y - pred) ** 2).sum()) / sst


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties sharing their mean rank (``scipy.stats.rankdata``'s default)."""
    x = np.asarray(x)
    order = np.argsort(x, kind="stable")
    xs = x[order]
    starts = np.flatnonzero(np.r_[True, xs[1:] != xs[:-1]])  # first position of each run of equal values
    ends = np.r_[starts[1:], len(x)]
    ranks = np.empty(len(x))
    ranks[order] = np.repeat((starts + ends + 1) / 2.0, ends - starts)
    return ranks


def spearman(y: np.ndarray, pred: np.ndarray) -> float:
    """Spearman's rho (``scipy.stats.spearmanr``): the Pearson correlation of average ranks, clipped to
    [-1, 1] as scipy's is; NaN (with a warning) when either input is constant. Here, not imported, because
    importing ``scipy.stats`` would be most of a probe job's start-up."""
    ry, rp = average_ranks(y), average_ranks(pred)
    ry -= ry.mean()
    rp -= rp.mean()
    return float(np.clip(ry @ rp / np.sqrt((ry @ ry) * (rp @ rp)), -1.0, 1.0))


def probe_metrics(y: np.ndarray, pred: np.ndarray, tasks: np.ndarray) -> dict:
    """R², Spearman rho, RMSE, MAE over all rows, and R² of each task's rows (NaN: constant labels)."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    if len(y) == 0:
        raise ValueError("no held-out rows to evaluate")
    rho = spearman(y, pred) if np.ptp(y) > 0 and np.ptp(pred) > 0 else float("nan")
    return {
        "r2": r2(y, pred),
        "spearman": float(rho),
        "rmse": math.sqrt(float(((y - pred) ** 2).mean())),
        "mae": float(np.abs(y - pred).mean()),
        "per_task_r2": {str(t): r2(y[tasks == t], pred[tasks == t]) for t in np.unique(tasks)},
    }
