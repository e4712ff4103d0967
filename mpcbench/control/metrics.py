"""Tracking metrics (spec section 7) and timing summaries. Position in m, yaw in rad, times in ms."""

from __future__ import annotations

import numpy as np

from mpcbench.spec.references import wrap_angle


def tracking_errors(X: np.ndarray, Xref: np.ndarray, npos: int, yaw_idx: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample position error norm over (x, y[, z]) [m] and wrapped absolute yaw error [rad]."""
    e_pos = np.linalg.norm(Xref[:, :npos] - X[:, :npos], axis=1)
    e_yaw = np.abs(wrap_angle(Xref[:, yaw_idx] - X[:, yaw_idx]))
    return e_pos, e_yaw


def rmse(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def tracking_metrics(X, Xref, npos: int, yaw_idx: int) -> dict:
    """{pos_rmse, pos_me, yaw_rmse, yaw_me} over the samples given (k = 0..K-1)."""
    ep, ey = tracking_errors(np.asarray(X), np.asarray(Xref), npos, yaw_idx)
    return {"pos_rmse": rmse(ep), "pos_me": float(np.max(ep)), "yaw_rmse": rmse(ey), "yaw_me": float(np.max(ey))}


def axis_metrics(X, Xref, names, yaw_idx: int) -> dict:
    """Per-axis RMSE/ME (x, y, ... and yaw wrapped), as the pool tables report them."""
    out = {}
    for i, n in enumerate(names):
        e = Xref[:, i] - X[:, i]
        if i == yaw_idx:
            e = wrap_angle(e)
        out[f"{n}_rmse"], out[f"{n}_me"] = rmse(e), float(np.max(np.abs(e)))
    return out


def time_summary_ms(seconds) -> dict:
    """first, median, p95, p99, max [ms]; first is step 0 alone, the rest over steps k >= 1."""
    s = np.asarray(seconds, float) * 1e3
    if len(s) == 0:
        return {"first": None, "median": None, "p95": None, "p99": None, "max": None}
    rest = s[1:] if len(s) > 1 else s
    return {
        "first": float(s[0]),
        "median": float(np.median(rest)),
        "p95": float(np.percentile(rest, 95)),
        "p99": float(np.percentile(rest, 99)),
        "max": float(np.max(rest)),
    }
