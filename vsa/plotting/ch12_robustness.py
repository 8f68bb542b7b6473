"""Figures of the robustness chapter: distributions over Monte Carlo runs, paired runs on the same plant.

Book chapter: ``book/12_robustness.ipynb``.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from .style import controller_style


def _plain_log_ticks(axis: Any, lo: float, hi: float) -> None:
    """Log-axis ticks as plain numbers at 1, 2, 5 per decade (powers of ten only if ``hi / lo > 300``)."""
    wide = lo > 0 and hi / lo > 300
    axis.set_major_locator(LogLocator(base=10, subs=(1.0,) if wide else (1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def fig_monte_carlo(table: Any, metrics: Mapping[str, str], by: str = "controller",
                    nominal: Mapping[str, Mapping[str, float]] | None = None,
                    bins: int = 20, logx: bool | Collection[str] = False) -> plt.Figure:
    """Distributions of measures over Monte Carlo runs (a DataFrame, one row each): histograms and ECDFs.

    One column of panels per column of ``metrics`` (-> axis label), one colour per group ``by``;
    runs with ``failed`` are left out (counted in the title); ``nominal[group][column]`` dashed;
    ``logx`` (all, or the named columns) uses log-spaced bins over the positive values.
    """
    ok = table[~table["failed"].astype(bool)] if "failed" in table else table
    n_failed = len(table) - len(ok)
    groups = list(dict.fromkeys(ok[by]))
    n = len(metrics)
    fig, axes = plt.subplots(2, n, figsize=(4.6 * n, 6.0), squeeze=False, sharex="col")
    for j, (col, label) in enumerate(metrics.items()):
        allv = np.asarray(ok[col], dtype=float)
        allv = allv[np.isfinite(allv)]
        log = bool(logx) if isinstance(logx, bool) else col in logx
        if log:
            pos = allv[allv > 0]
            lo, hi = (pos.min(), pos.max()) if pos.size else (1.0, 10.0)
            edges = np.logspace(np.log10(lo), np.log10(hi if hi > lo else 10 * lo), bins + 1)
        else:
            edges = np.histogram_bin_edges(allv, bins=bins)
        for i, g in enumerate(groups):
            v = np.sort(np.asarray(ok.loc[ok[by] == g, col], dtype=float))
            st = controller_style(g, i)
            axes[0, j].hist(v, bins=edges, histtype="stepfilled", alpha=0.35, color=st["color"])
            axes[0, j].hist(v, bins=edges, histtype="step", color=st["color"], lw=1.2)
            axes[1, j].step(np.concatenate([[v[0]], v]), np.arange(v.size + 1) / v.size,
                            where="post", color=st["color"], lw=1.4,
                            label=f"{g}: median {np.median(v):.3g}, p95 {np.percentile(v, 95):.3g}")
            if nominal and g in nominal and col in nominal[g]:
                for a in axes[:, j]:
                    a.axvline(nominal[g][col], color=st["color"], ls="--", lw=1.0)
        if log:
            axes[0, j].set_xscale("log")
            _plain_log_ticks(axes[1, j].xaxis, edges[0], edges[-1])
        axes[0, j].set_ylabel("runs")
        axes[1, j].set_ylabel("fraction of runs ≤ value")
        axes[1, j].set_xlabel(label)
        axes[1, j].legend(fontsize=7, loc="lower right")
        for a in axes[:, j]:
            a.grid(alpha=0.3)
    fig.suptitle(f"{len(ok)} runs ({n_failed} failed)"
                 + ("; dashed: nominal plant" if nominal else ""), fontsize=10)
    fig.tight_layout()
    return fig


def fig_paired_runs(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray],
                    labels: tuple[str, str] = ("SLMPC", "NMPC (RTI)"), log: bool = False) -> plt.Figure:
    """Paired runs of two controllers on the same plants: ``a[measure]`` (n,) against ``b[measure]`` (n,).

    One scatter per measure with the diagonal; each title gives the share of plants where
    ``labels[0]`` has the smaller value.
    """
    names = list(a)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.0), squeeze=False)
    for ax, name in zip(axes[0], names):
        x, y = np.asarray(a[name], dtype=float), np.asarray(b[name], dtype=float)
        ax.scatter(x, y, s=12, color="C0", alpha=0.7)
        lo = float(min(np.nanmin(x), np.nanmin(y)))
        hi = float(max(np.nanmax(x), np.nanmax(y)))
        ax.plot([lo, hi], [lo, hi], color="0.4", lw=0.8, ls="--")
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
            _plain_log_ticks(ax.xaxis, lo, hi)
            _plain_log_ticks(ax.yaxis, lo, hi)
        ax.set_xlabel(f"{labels[0]}: {name}", fontsize=8)
        ax.set_ylabel(f"{labels[1]}: {name}", fontsize=8)
        ax.set_title(f"{labels[0]} smaller in {100 * np.mean(x < y):.0f}% of the plants",
                     fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
