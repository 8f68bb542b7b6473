"""Measures of a closed-loop run: tracking RMSE, timing statistics, constraint violation, smoothness.

Book chapter: ``book/08_reproduction.ipynb``.
"""
from __future__ import annotations

import numpy as np


def rmse_deg(result, output: int = 0) -> float:
    """Root-mean-square error of output ``output`` over all samples, in degrees (Sec. IV).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> rmse_deg(SimpleNamespace(y=np.array([[0.0, 0], [np.deg2rad(2.0), 0]]), r=np.zeros((2, 2))))
    1.4142135623730951
    """
    err = np.rad2deg(np.asarray(result.y)[:, output] - np.asarray(result.r)[:, output])
    return float(np.sqrt(np.mean(err**2)))


def timing_ms(compute_time: np.ndarray) -> dict:
    """``mean``, ``median``, ``p95``, ``p99`` and ``max`` of per-step times (s), in milliseconds.

    Examples
    --------
    >>> timing_ms(np.array([1e-3, 2e-3, 3e-3]))["median"]
    2.0
    """
    t = np.asarray(compute_time, dtype=float) * 1e3
    return {"mean": float(t.mean()), "median": float(np.median(t)), "p95": float(np.percentile(t, 95)),
            "p99": float(np.percentile(t, 99)), "max": float(t.max())}


def constraint_violations(result, model) -> dict:
    """Largest violation of each state constraint and input bound over the run, by name (0 where it held)."""
    rows = model.state_constraints
    out = dict(zip(rows.names, map(float, rows.violation(result.x).max(axis=0))))
    u = np.asarray(result.u)
    out.update(zip(model.input_names, map(float, np.maximum(0.0, np.maximum(model.u_lower - u, u - model.u_upper))
                                                 .max(axis=0))))
    return out


def total_variation(u: np.ndarray) -> np.ndarray:
    """``sum_k |u^{k+1} - u^k|`` of each input, shape (n_u,): the smoothness measure.

    Examples
    --------
    >>> total_variation(np.array([[0.0], [1.0], [0.5]])).tolist()
    [1.5]
    """
    return np.abs(np.diff(np.asarray(u, dtype=float), axis=0)).sum(axis=0)


def summarize(result, model) -> dict:
    """Every measure of a run, JSON-ready: ``rmse_deg``, ``time_ms``, ``violation``, ``total_variation``,
    ``status_counts``, ``n``."""
    status, counts = np.unique(np.asarray(result.status), return_counts=True)
    return {"rmse_deg": rmse_deg(result), "time_ms": timing_ms(result.compute_time),
            "violation": constraint_violations(result, model),
            "total_variation": dict(zip(model.input_names, map(float, total_variation(result.u)))),
            "status_counts": {str(s): int(c) for s, c in zip(status, counts)}, "n": int(len(result.t))}
