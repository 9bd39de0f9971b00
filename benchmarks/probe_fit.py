"""Ridge probe fit at the paper's scale: vlaprobe's RidgeProbe against scikit-learn's GridSearchCV over the
same alpha grid and grouped folds, and against computing X^T X once, in one run.

Synthetic data: 311,719 rows x 2,048 float32 features (correlated through a shared low-rank part, with
per-column offsets and scales), a linear target plus noise, 1,400 trajectories in 500 demo groups; 13
alphas, 5 grouped folds. Each method runs in its own subprocess (same seeded data) so its peak RSS is its
own. Prints a JSON summary with times, ratios, the chosen alphas, held-out R² and memory over the size of X.

    python benchmarks/probe_fit.py                    # paper scale (scikit-learn part takes minutes)
    python benchmarks/probe_fit.py --rows 50000       # quicker
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np
from harness import report

REFERENCE = (
    "scikit-learn's `GridSearchCV(make_pipeline(StandardScaler(), Ridge()), cv=GroupKFold)` and one `X.T @ X`"
)


def make_data(rows: int, dim: int, seed: int = 0, chunk: int = 20000):
    """Rows drawn with ``seed`` from one fixed generative process (mixing, scales, offsets, weights)."""
    par = np.random.default_rng(1234)
    mix = par.standard_normal((64, dim), dtype=np.float32) * np.float32(0.3)
    scale = par.uniform(0.2, 5.0, dim).astype(np.float32)
    offset = par.uniform(-3, 3, dim).astype(np.float32)
    w = np.zeros(dim)
    w[par.choice(dim, 200, replace=False)] = par.standard_normal(200) * 0.05
    rng = np.random.default_rng(seed)
    X = np.empty((rows, dim), np.float32)
    for lo in range(0, rows, chunk):
        z = rng.standard_normal((min(chunk, rows - lo), dim), dtype=np.float32)
        X[lo : lo + chunk] = (z + z[:, :64] @ mix) * scale + offset
    y = np.concatenate([X[lo : lo + chunk].astype(np.float64) @ (w / scale) for lo in range(0, rows, chunk)])
    y += rng.standard_normal(rows) * 0.5 * y.std()
    traj = np.sort(rng.integers(0, 1400, rows))  # contiguous trajectories
    groups = traj % 500  # 1,400 trajectories over 500 (task, initial state) groups
    return X, y, groups


def held_out_r2(predict, dim: int, seed: int) -> float:
    Xt, yt, _ = make_data(30000, dim, seed=seed)  # fresh rows of the same generative process
    return 1.0 - float(((yt - predict(Xt)) ** 2).sum()) / float(((yt - yt.mean()) ** 2).sum())


def worker(method: str, rows: int, dim: int, alphas: list[float], cv: int) -> dict:
    X, y, groups = make_data(rows, dim)
    if method == "vlaprobe":  # imports outside the timed region
        from vlaprobe.probes import RidgeProbe
    elif method == "sklearn":
        from sklearn.linear_model import Ridge
        from sklearn.model_selection import GridSearchCV, GroupKFold
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    t0 = time.perf_counter()
    out: dict = {"method": method}
    if method == "xtx":
        G = X.T @ X
        out["checksum"] = float(G[0, 0])
    elif method == "vlaprobe":
        probe = RidgeProbe(alphas=alphas, cv=cv).fit(X, y, groups)
        out["fit_s"] = time.perf_counter() - t0
        out["alpha"] = probe.alpha_
        out["cv_r2"] = probe.cv_scores_.tolist()
        del X
        out["held_out_r2"] = held_out_r2(probe.predict, dim, seed=1)
    elif method == "sklearn":
        search = GridSearchCV(
            make_pipeline(StandardScaler(), Ridge()), {"ridge__alpha": alphas}, cv=GroupKFold(cv), n_jobs=1
        ).fit(X, y, groups=groups)
        out["fit_s"] = time.perf_counter() - t0
        out["alpha"] = float(search.best_params_["ridge__alpha"])
        out["cv_r2"] = search.cv_results_["mean_test_score"].tolist()
        del X
        out["held_out_r2"] = held_out_r2(search.predict, dim, seed=1)
    out.setdefault("fit_s", time.perf_counter() - t0)
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out["rss_with_data_bytes"] = base_rss
    out["x_bytes"] = rows * dim * 4
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=311_719)
    ap.add_argument("--dim", type=int, default=2048)
    ap.add_argument("--cv", type=int, default=5)
    ap.add_argument("--skip-sklearn", action="store_true")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    from vlaprobe.probes import DEFAULT_ALPHAS

    alphas = list(DEFAULT_ALPHAS)
    if args.worker:
        print(json.dumps(worker(args.worker, args.rows, args.dim, alphas, args.cv)))
        return
    results = {}
    for method in ["xtx", "vlaprobe"] + ([] if args.skip_sklearn else ["sklearn"]):
        res = subprocess.run(
            [
                sys.executable,
                __file__,
                "--worker",
                method,
                "--rows",
                str(args.rows),
                "--dim",
                str(args.dim),
                "--cv",
                str(args.cv),
            ],
            capture_output=True,
            text=True,
        )
        if res.returncode != 0:
            raise SystemExit(f"{method} failed:\n{res.stderr[-3000:]}")
        results[method] = json.loads(res.stdout.strip().splitlines()[-1])
        r = results[method]
        print(
            f"{method:9s} {r['fit_s']:8.2f} s  peak RSS {r['peak_rss_bytes'] / 2**30:.2f} GiB "
            f"(X {r['x_bytes'] / 2**30:.2f} GiB)",
            file=sys.stderr,
        )
    v, x = results["vlaprobe"], results["xtx"]
    summary = {
        "rows": args.rows,
        "dim": args.dim,
        "alphas": len(alphas),
        "folds": args.cv,
        "xtx_s": x["fit_s"],
        "vlaprobe_s": v["fit_s"],
        "vlaprobe_over_xtx": v["fit_s"] / x["fit_s"],
        "vlaprobe_peak_over_x": v["peak_rss_bytes"] / v["x_bytes"],
        "vlaprobe_extra_over_x": (v["peak_rss_bytes"] - v["rss_with_data_bytes"]) / v["x_bytes"],
        "vlaprobe_alpha": v["alpha"],
        "vlaprobe_held_out_r2": v["held_out_r2"],
    }
    if "sklearn" in results:
        s = results["sklearn"]
        summary |= {
            "sklearn_s": s["fit_s"],
            "speedup_vs_sklearn": s["fit_s"] / v["fit_s"],
            "sklearn_alpha": s["alpha"],
            "sklearn_held_out_r2": s["held_out_r2"],
            "same_alpha": s["alpha"] == v["alpha"],
            "held_out_r2_abs_diff": abs(s["held_out_r2"] - v["held_out_r2"]),
            "cv_r2_max_abs_diff": float(np.max(np.abs(np.subtract(s["cv_r2"], v["cv_r2"])))),
            "sklearn_peak_over_x": s["peak_rss_bytes"] / s["x_bytes"],
        }
    ratio = summary["vlaprobe_over_xtx"]
    headline = f"RidgeProbe {v['fit_s']:.1f} s against one X^T X {x['fit_s']:.1f} s ({ratio:.2f}x)"
    if "sklearn" in results:
        headline += (
            f" and scikit-learn {summary['sklearn_s']:.0f} s ({summary['speedup_vs_sklearn']:.0f}x faster)"
        )
    report(__file__, summary, headline + f"; peak memory {summary['vlaprobe_peak_over_x']:.2f}x X")


if __name__ == "__main__":
    main()
