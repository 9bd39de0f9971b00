"""Standardized ridge probes with the penalty chosen by grouped K-fold cross-validation, fast.

The data are read once: per fold, the row count, feature sums, target sums and the Gram matrix of the
features (shifted by a mean of leading rows, accumulated in float64 from one symmetric rank-k update per
chunk). Every fold's training part is then the
total minus that fold, so each fold's standardization (training-part mean and standard deviation, as a
``StandardScaler`` fitted on it would have), its ridge solutions for all alphas (one tridiagonal
reduction) and its validation R² (quadratic forms in the held-out fold's own sums) come without
touching the rows again. The result equals ``GridSearchCV(make_pipeline(StandardScaler(), Ridge(alpha)),
cv=GroupKFold(cv))`` scored by R², followed by a refit on all training rows at the chosen alpha.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# 13 strengths, half-decades from 1e-2 to 1e4 (rounded); also the default of the config's probes.alphas.
DEFAULT_ALPHAS = (0.01, 0.0316, 0.1, 0.316, 1.0, 3.16, 10.0, 31.6, 100.0, 316.0, 1000.0, 3160.0, 10000.0)


class ProbeInputError(ValueError):
    """Input a probe cannot be fitted on (too few groups, constant target, non-finite values, ...)."""


def group_folds(groups: np.ndarray, n_folds: int) -> np.ndarray:
    """Fold index of every row, groups kept whole: largest groups first, each to the lightest fold.

    This is scikit-learn's ``GroupKFold`` (no shuffle) assignment, so cross-validation scores can be
    checked against it.
    """
    uniq, inverse = np.unique(np.asarray(groups), return_inverse=True)
    if n_folds < 2:
        raise ProbeInputError(f"cv must be >= 2 folds, got {n_folds}")
    if len(uniq) < n_folds:
        raise ProbeInputError(
            f"fewer groups ({len(uniq)}) than cross-validation folds (cv={n_folds}): lower "
            f"probes.cv or add episodes/tasks"
        )
    sizes = np.bincount(inverse)
    order = np.argsort(sizes, kind="stable")[::-1]
    load = np.zeros(n_folds)
    fold_of_group = np.zeros(len(uniq), dtype=np.int64)
    for g in order:
        f = int(np.argmin(load))
        load[f] += sizes[g]
        fold_of_group[g] = f
    return fold_of_group[inverse]


@dataclass
class _Sums:
    """Sufficient statistics of a set of rows (features shifted by ``shift``, targets by ``yshift``)."""

    n: float
    sx: np.ndarray  # (d,)
    sy: float
    syy: float
    sxy: np.ndarray  # (d,)
    gram: np.ndarray  # (d, d)
    value: np.ndarray | None = None  # (d,) a column's value where it is constant on these rows, else NaN

    def __sub__(self, o: _Sums) -> _Sums:
        return _Sums(
            self.n - o.n,
            self.sx - o.sx,
            self.sy - o.sy,
            self.syy - o.syy,
            self.sxy - o.sxy,
            self.gram - o.gram,
        )


def _merge(parts: list[_Sums]) -> _Sums:
    """The sums of a union of row sets."""
    return _Sums(
        sum(p.n for p in parts),
        sum(p.sx for p in parts),
        sum(p.sy for p in parts),
        sum(p.syy for p in parts),
        sum(p.sxy for p in parts),
        sum(p.gram for p in parts),
        _constant_value(parts),
    )


def _constant_value(parts: list[_Sums]) -> np.ndarray:
    """Per column, the common value if it is constant on every part with the same value, else NaN."""
    vals = np.stack([p.value for p in parts])
    same = np.all(vals == vals[0], axis=0)  # NaN never equals: non-constant parts fail
    return np.where(same, vals[0], np.nan)


def _fold_sums(
    X: np.ndarray,
    y: np.ndarray,
    folds: np.ndarray,
    n_folds: int,
    shift: np.ndarray,
    yshift: float,
    chunk: int,
) -> list[_Sums]:
    """One pass over the rows: the sufficient statistics of every fold, in coordinates centered at ``shift``.

    Per chunk of a fold's rows: one contiguous gather, centering at that fold's own provisional mean (of
    its leading rows), one symmetric rank-k update (``xc.T @ xc``, BLAS syrk in the working precision) and
    two matrix-vector products for the sums, accumulated in float64. Each fold's sums are then moved to
    the common ``shift`` exactly in float64 (parallel axes), so float32 rounding is relative to each fold's
    own spread, not to the distance between folds. A column constant in a fold is exactly zero there (the
    mean of equal float values is that value), so constant columns are recognised exactly, before rounding.
    """
    d = X.shape[1]
    work = np.float64 if X.dtype == np.float64 else np.float32
    out = []
    for f in range(n_folds):
        rows = np.flatnonzero(folds == f)
        own = X[rows[:16384]].mean(axis=0, dtype=np.float64)
        own_w = own.astype(work)
        own = own_w.astype(np.float64)  # the shift actually subtracted
        s = _Sums(float(len(rows)), np.zeros(d), 0.0, 0.0, np.zeros(d), np.zeros((d, d)))
        for lo in range(0, len(rows), chunk):
            idx = rows[lo : lo + chunk]
            xc = X[idx]  # fancy indexing: a fresh contiguous copy (much faster than np.take(out=))
            xc -= own_w
            yc = y[idx] - yshift
            s.gram += xc.T @ xc
            s.sx += np.ones(len(idx), work) @ xc
            s.sxy += yc.astype(work) @ xc
            s.sy += float(yc.sum())
            s.syy += float(yc @ yc)
        # Exactly constant columns of this fold: centered at their own value, they are exactly zero.
        s.value = np.where(np.diag(s.gram) == 0, own, np.nan)
        delta = own - shift  # x - shift = (x - own) + delta
        # delta sx^T + sx delta^T + n delta delta^T as M + M^T, M = delta (sx + n delta / 2)^T: one outer
        # product and two in-place sums instead of three products and their temporaries (d^2 each).
        m = np.outer(delta, s.sx + 0.5 * s.n * delta)
        s.gram += m
        s.gram += m.T
        s.sxy += delta * s.sy
        s.sx += s.n * delta
        out.append(s)
    return out


def _standardized(tr: _Sums):
    """Mean, scale, standardized Gram and cross-product of a training part, from its sums."""
    mu = tr.sx / tr.n
    A = np.outer(mu, -tr.n * mu)  # the centered Gram, gram - n mu mu^T (a new array: the sums stay intact)
    A += tr.gram
    var = np.clip(np.diag(A) / tr.n, 0.0, None)
    scale = np.sqrt(var)
    # Constant columns get scale 1, as in StandardScaler, and an exactly zero row and column: their
    # standardized values are 0 and they take no weight.
    const = ~np.isnan(tr.value) | (scale < 10 * np.finfo(np.float64).eps * np.maximum(1.0, np.abs(mu)))
    scale[const] = 1.0
    A[const, :] = 0.0
    A[:, const] = 0.0
    A /= scale[:, None]
    A /= scale[None, :]
    ybar = tr.sy / tr.n
    b = (tr.sxy - tr.n * mu * ybar) / scale
    b[const] = 0.0
    return mu, scale, A, b, ybar


def ridge_path(A: np.ndarray, b: np.ndarray, alphas: np.ndarray) -> np.ndarray:
    """Solutions of (A + alpha I) w = b for every alpha (columns), from one tridiagonal reduction.

    A = Q T Q^T (LAPACK ``dsytrd``, Householder reflectors); each alpha is then a tridiagonal SPD solve
    (``dptsv``; ``dgtsv`` where rounding made it indefinite) between applying Q^T and Q, O(d) and O(d^2)
    instead of a factorization per alpha, and cheaper than a full eigendecomposition (no eigenvectors).
    """
    from scipy.linalg import lapack

    n = len(b)
    if n == 1:
        return (b[0] / (A[0, 0] + alphas))[None, :]
    lwork = int(lapack.dsytrd_lwork(n, lower=1)[0])
    c, diag, off, tau, info = lapack.dsytrd(A, lower=1, lwork=max(lwork, n))
    if info != 0:
        raise np.linalg.LinAlgError(f"dsytrd failed (info={info})")
    z = np.array(b, dtype=np.float64)
    for i in range(n - 1):  # Q^T b = H(n-1) ... H(1) b
        v = c[i + 1 :, i].copy()
        v[0] = 1.0
        z[i + 1 :] -= tau[i] * v * (v @ z[i + 1 :])
    Y = np.empty((n, len(alphas)))
    for j, a in enumerate(alphas):
        _, _, Y[:, j], info = lapack.dptsv(diag + a, off, z)
        if info != 0:  # T + aI numerically indefinite (a rank-deficient float32 Gram, a small alpha): the
            # same tridiagonal system by LU with partial pivoting, still O(d); only an exactly singular one
            # needs the eigenvalues (a full ``eigh`` costs about 2.5 times the reduction at d = 2944).
            *_, x, info = lapack.dgtsv(off, diag + a, off, z[:, None])
            Y[:, j] = x[:, 0]
            if info != 0:
                lam, V = np.linalg.eigh(A)
                return V @ ((V.T @ b)[:, None] / (lam[:, None] + alphas[None, :]))
    for i in range(n - 2, -1, -1):  # Q Y = H(1) ... H(n-1) Y
        v = c[i + 1 :, i].copy()
        v[0] = 1.0
        Y[i + 1 :] -= tau[i] * np.outer(v, v @ Y[i + 1 :])
    return Y


def _r2_from_sums(val: _Sums, U: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """R² on a fold for predictions ``x @ U[:, j] + c0[j]`` (shifted coordinates), from the fold's sums."""
    GU = val.gram @ U
    sse = (
        val.syy
        - 2 * (U.T @ val.sxy)
        - 2 * c0 * val.sy
        + np.einsum("ij,ij->j", U, GU)
        + 2 * c0 * (U.T @ val.sx)
        + val.n * c0**2
    )
    sst = val.syy - val.sy**2 / val.n
    if sst <= 1e-10 * val.syy:  # a constant target on this fold (up to the rounding of its sums)
        return np.where(np.isclose(sse, 0.0), 1.0, 0.0)  # scikit-learn's convention for a constant fold
    return 1.0 - sse / sst


class RidgeProbe:
    """A linear ridge probe on standardized features; ``alpha_`` chosen by grouped K-fold CV (R²).

    After ``fit``: ``alpha_``, ``cv_scores_`` (mean validation R² per alpha), ``mean_``, ``scale_``
    (the training-set standardization), ``coef_`` (on standardized features) and ``intercept_``.
    """

    def __init__(self, alphas=DEFAULT_ALPHAS, cv: int = 5, chunk_rows: int = 8192):
        self.alphas = np.asarray(sorted(float(a) for a in alphas), dtype=np.float64)
        if len(self.alphas) == 0 or np.any(self.alphas <= 0):
            raise ProbeInputError(f"alphas must be positive and non-empty, got {list(alphas)}")
        self.cv = int(cv)
        self.chunk_rows = int(chunk_rows)

    def fit(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray) -> RidgeProbe:
        X = np.asarray(X)
        y = np.asarray(y, dtype=np.float64)
        if X.ndim != 2 or len(X) != len(y) or len(y) != len(groups):
            raise ProbeInputError(
                f"X must be (n, d) with one target and one group per row; got X {X.shape}, "
                f"y {y.shape}, groups {np.shape(groups)}"
            )
        if X.dtype not in (np.float32, np.float64):
            X = X.astype(np.float64)
        if not np.all(np.isfinite(y)):
            raise ProbeInputError("the target has NaN or inf values")
        if np.ptp(y) == 0:
            raise ProbeInputError(f"the target is constant ({y[0]!r}) on the training part: nothing to probe")
        folds = group_folds(groups, self.cv)
        # Shifting by a mean of leading rows conditions the float32 Gram; any shift is exact algebraically.
        shift = X[:16384].mean(axis=0, dtype=np.float64)
        if not np.all(np.isfinite(shift)):
            shift = np.zeros(X.shape[1])
        yshift = float(y.mean())
        sums = _fold_sums(X, y, folds, self.cv, shift, yshift, self.chunk_rows)
        if not all(np.isfinite(s.gram).all() and np.isfinite(s.sx).all() for s in sums):
            bad = int(np.flatnonzero(~np.all(np.isfinite(X), axis=1))[0])  # only on this error path
            raise ProbeInputError(f"features have NaN or inf values (first at row {bad})")
        total = _merge(sums)
        scores = np.zeros((self.cv, len(self.alphas)))
        for f, val in enumerate(sums):
            tr = total - val  # the training part of fold f
            tr.value = _constant_value([s for j, s in enumerate(sums) if j != f])
            mu, scale, A, b, ybar = _standardized(tr)
            U = ridge_path(A, b, self.alphas) / scale[:, None]  # (d, n_alphas), one factorization
            scores[f] = _r2_from_sums(val, U, ybar - mu @ U)
        self.cv_scores_ = scores.mean(axis=0)
        self.fold_scores_ = scores
        self.alpha_ = float(self.alphas[int(np.argmax(self.cv_scores_))])
        mu, scale, A, b, ybar = _standardized(total)
        A[np.diag_indices_from(A)] += self.alpha_
        from scipy.linalg import cho_factor, cho_solve

        try:
            coef = cho_solve(cho_factor(A, check_finite=False), b, check_finite=False)
        except np.linalg.LinAlgError:  # numerically indefinite: the same system by eigenvalues
            lam, V = np.linalg.eigh(A)
            coef = V @ ((V.T @ b) / lam)
        self.coef_ = coef
        self.scale_ = scale
        self.mean_ = mu + shift
        self.intercept_ = ybar + yshift
        self.n_features_in_ = X.shape[1]
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Scores of rows of ``X`` (raw features; standardized with the training statistics)."""
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ProbeInputError(f"expected (n, {self.n_features_in_}) features, got {X.shape}")
        u = self.coef_ / self.scale_
        c0 = self.intercept_ - self.mean_ @ u
        out = np.empty(len(X), dtype=np.float64)
        for lo in range(0, len(X), self.chunk_rows):  # bounded memory: never a float64 copy of all of X
            out[lo : lo + self.chunk_rows] = X[lo : lo + self.chunk_rows].astype(np.float64) @ u + c0
        return out

    def state(self) -> dict[str, np.ndarray]:
        """Everything needed to score new features (and the CV record), as arrays for ``np.savez``."""
        return {
            "mean": self.mean_,
            "scale": self.scale_,
            "coef": self.coef_,
            "intercept": np.float64(self.intercept_),
            "alpha": np.float64(self.alpha_),
            "alphas": self.alphas,
            "cv_scores": self.cv_scores_,
            "fold_scores": self.fold_scores_,
        }

    @classmethod
    def from_state(cls, state) -> RidgeProbe:
        probe = cls(alphas=np.asarray(state["alphas"]), cv=len(state["fold_scores"]))
        probe.mean_, probe.scale_ = np.asarray(state["mean"]), np.asarray(state["scale"])
        probe.coef_, probe.intercept_ = np.asarray(state["coef"]), float(state["intercept"])
        probe.alpha_, probe.cv_scores_ = float(state["alpha"]), np.asarray(state["cv_scores"])
        probe.fold_scores_ = np.asarray(state["fold_scores"])
        probe.n_features_in_ = len(probe.coef_)
        return probe
