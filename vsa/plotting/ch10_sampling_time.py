"""Figures of the sampling-time chapter: tracking error and computation time over a swept setting.

Book chapter: ``book/10_sampling_time.ipynb``. The tables are pandas DataFrames or dicts of arrays,
one row per run.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FixedLocator, NullLocator

from .style import BOUND_STYLE


def _col(table: Any, name: str) -> np.ndarray:
    return np.asarray(table[name], dtype=float)


def _dodge(x: np.ndarray, j: int, n: int) -> np.ndarray:
    """``x`` moved sideways (on a log axis) by a few per cent for entry ``j`` of ``n``."""
    return x * (1.0 + 0.035 * (j - (n - 1) / 2))


def _spread(ax: Any, x: np.ndarray, med: np.ndarray, p95: np.ndarray, worst: np.ndarray, color: str) -> None:
    """A bar from the median to the 95th percentile, and a cross at the worst case."""
    ax.vlines(x, med, p95, color=color, lw=3.0, alpha=0.45)
    ax.plot(x, worst, ls="none", marker="x", color=color, ms=6)


def _log_x(axes: tuple, values: list[float], xlabel: str) -> tuple[float, float]:
    """Log x axes ``(rmse, time)`` with a tick at every value that occurs; returns the limits."""
    ticks = sorted(set(np.round(values, 9)))
    lo, hi = min(ticks) / 1.25, max(ticks) * 1.25
    for a in axes:
        a.set_xscale("log")
        a.set_xlim(lo, hi)
        a.xaxis.set_major_locator(FixedLocator(ticks))
        a.xaxis.set_minor_locator(NullLocator())
        a.set_xticklabels([f"{t:g}" for t in ticks])
        a.set_xlabel(xlabel)
        a.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("RMSE of the link angle (deg)")
    return lo, hi


def fig_rmse_time(series: Mapping[str, Any], x: str = "Ts",
                  markers: Mapping[str, Mapping[str, float]] | None = None, Ts: float | None = None,
                  styles: Mapping[str, dict] | None = None, timed: tuple[str, ...] | None = None,
                  xlabel: str | None = None, title: str = "") -> plt.Figure:
    """RMSE (deg) and time per step (ms: median, bar to p95, cross at the worst) over the column ``x``.

    Each table of ``series`` has the columns ``x``, ``rmse_deg``, ``time_ms_median``, ``time_ms_p95``,
    ``time_ms_max``; ``markers`` are single runs with the same keys (large open markers). ``x = "Ts"``
    (s) is drawn in ms with the real-time diagonal time = Ts; another column with the limit ``Ts``
    (s) if given. Only the labels in ``timed`` (default all) are drawn on the time panel.
    """
    styles = styles or {}
    markers = markers or {}
    scale = 1e3 if x == "Ts" else 1.0
    timed = tuple(series) + tuple(markers) if timed is None else tuple(timed)
    fig, (ax_e, ax_t) = plt.subplots(1, 2, figsize=(11, 5.4), sharex=True)
    xs_all: list[float] = []
    n_timed = max(1, len(timed))
    for i, (label, tab) in enumerate(series.items()):
        st = {"color": f"C{i}", "marker": "o", "ls": "-", **styles.get(label, {})}
        xv = scale * _col(tab, x)
        order = np.argsort(xv)
        xv = xv[order]
        xs_all += list(xv)
        ax_e.plot(xv, _col(tab, "rmse_deg")[order], label=label, lw=1.3, ms=5, **st)
        if label in timed:
            dodge = _dodge(xv, timed.index(label), n_timed)
            med = _col(tab, "time_ms_median")[order]
            ax_t.plot(dodge, med, lw=1.3, ms=5, label=f"{label}: median", **st)
            _spread(ax_t, dodge, med, _col(tab, "time_ms_p95")[order], _col(tab, "time_ms_max")[order],
                    st["color"])
    for i, (label, row) in enumerate(markers.items()):
        st = {"color": f"C{i + len(series)}", "marker": "s",
              **{k: v for k, v in styles.get(label, {}).items() if k in ("color", "marker")}}
        xv = scale * float(row[x])
        xs_all.append(xv)
        ax_e.plot([_dodge(xv, i, len(markers))], [float(row["rmse_deg"])], ls="none", ms=10, mfc="none",
                  mew=1.8, label=label, **st)
        if label in timed:
            xd = _dodge(xv, timed.index(label), n_timed)
            med = float(row["time_ms_median"])
            ax_t.plot([xd], [med], ls="none", ms=10, mfc="none", mew=1.8, label=f"{label}: median", **st)
            _spread(ax_t, [xd], [med], [float(row["time_ms_p95"])], [float(row["time_ms_max"])], st["color"])
    lo, hi = _log_x((ax_e, ax_t), xs_all, xlabel or ("sampling time $T_s$ (ms)" if x == "Ts" else x))
    if x == "Ts":
        grid_ms = np.geomspace(lo, hi, 50)
        ax_t.plot(grid_ms, grid_ms, **BOUND_STYLE, label="real-time limit: time = Ts")
    elif Ts is not None:
        ax_t.axhline(1e3 * Ts, **BOUND_STYLE, label=f"real-time limit: Ts = {1e3 * Ts:g} ms")
    ax_t.set_yscale("log")
    for a in (ax_e, ax_t):
        a.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    ax_t.set_ylabel("computation time per step (ms)\nmedian, bar to p95, x: worst case")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def fig_formulations(table: Any, formulations: tuple[str, ...] | None = None, title: str = "") -> plt.Figure:
    """RMSE (deg) and time per step / Ts (p99 line, cross at the worst) of each QP formulation over ``Ts``.

    ``table`` has the columns ``formulation``, ``Ts`` (s), ``rmse_deg``, ``time_ms_p99``, ``time_ms_max``;
    ``formulations`` picks and orders them (default: as they first occur).
    """
    form = np.asarray(table["formulation"], dtype=object)
    names = tuple(dict.fromkeys(form)) if formulations is None else tuple(formulations)
    ts_ms = 1e3 * _col(table, "Ts")
    fig, (ax_e, ax_t) = plt.subplots(1, 2, figsize=(11, 4.6), sharex=True)
    markers = ("o", "s", "^", "D", "v")
    for i, name in enumerate(names):
        sel = np.flatnonzero(form == name)
        sel = sel[np.argsort(ts_ms[sel])]
        x = ts_ms[sel]
        st = dict(color=f"C{i}", marker=markers[i % len(markers)])
        ax_e.plot(x, _col(table, "rmse_deg")[sel], ls="-", lw=1.3, ms=5, label=name, **st)
        xd = _dodge(x, i, len(names))
        ax_t.plot(xd, _col(table, "time_ms_p99")[sel] / x, ls="-", lw=1.3, ms=5, label=f"{name}: p99", **st)
        ax_t.plot(xd, _col(table, "time_ms_max")[sel] / x, ls="none", marker="x", color=st["color"], ms=6)
    ax_t.axhline(1.0, **BOUND_STYLE, label="real-time limit: time = Ts")
    ax_t.set_yscale("log")
    _log_x((ax_e, ax_t), list(ts_ms), "sampling time $T_s$ (ms), horizon 200 ms")
    for a in (ax_e, ax_t):
        a.legend(fontsize=8)
    ax_t.set_ylabel("time per step / $T_s$\np99 (line), x: worst step")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
