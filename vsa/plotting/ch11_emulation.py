"""Figures of the emulation chapter: velocity estimates, one state of several runs, summaries, sensitivities.

Book chapter: ``book/11_emulation.ipynb`` (also ``book/11b_estimation.ipynb``).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from .style import controller_style, draw_bounds, quantity_bounds, state_series


def _window(t: np.ndarray, t_window: tuple[float, float] | None) -> np.ndarray:
    """Samples of ``t`` inside ``t_window`` (s, both ends, 1 ns slack); all if ``None``."""
    t = np.asarray(t, dtype=float)
    if t_window is None:
        return np.ones(t.size, dtype=bool)
    return (t >= t_window[0] - 1e-9) & (t <= t_window[1] + 1e-9)


def fig_velocity_estimates(t: np.ndarray, true: np.ndarray, estimates: Mapping[str, np.ndarray],
                           bound: float | None = None, t_window: tuple[float, float] | None = None,
                           ylabel: str = r"$\dot\theta_1$ (rad/s)") -> plt.Figure:
    """A true velocity (N,) and its estimates (N,) held over a sample, and estimate minus true with its RMS.

    ``bound`` draws ``|v| <= bound`` dotted; ``t_window`` (s) limits the time range.
    """
    t = np.asarray(t, dtype=float)
    true = np.asarray(true, dtype=float)
    w = _window(t, t_window)
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(10, 5.2), sharex=True,
                                 gridspec_kw=dict(height_ratios=[1.6, 1]))
    a0.plot(t[w], true[w], color="0.55", lw=2.5, alpha=0.7, marker="o", ms=2.5, label="true")
    a1.axhline(0.0, color="0.55", lw=1.0)
    for i, (name, est) in enumerate(estimates.items()):
        est = np.asarray(est, dtype=float)
        err = est[w] - true[w]
        a0.step(t[w], est[w], where="post", color=f"C{i}", lw=1.1, label=name)
        a1.step(t[w], err, where="post", color=f"C{i}", lw=1.1,
                label=f"{name} (RMS {np.sqrt(np.mean(err ** 2)):.2f})")
    if bound is not None:
        draw_bounds(a0, -bound, bound)
    a0.set_ylabel(ylabel)
    a1.set_ylabel("estimate − true")
    a1.set_xlabel("t (s)")
    for a in (a0, a1):
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=2, loc="best")
    fig.tight_layout()
    return fig


def fig_state_variants(results: Mapping[str, Mapping[str, Any]], model: Any, state: str = "dtheta1",
                       t_window: tuple[float, float] | None = None) -> plt.Figure:
    """State ``state`` of runs ``results[panel][variant]``, one panel per controller, its bound violations.

    The first variant of each panel is drawn thick grey; the state in the model's unit.
    """
    s = state_series(model, state, degrees=False)
    bounds = quantity_bounds(model, state)
    fig, axes = plt.subplots(len(results), 1, figsize=(10, 2.9 * len(results)), sharex=True, squeeze=False)
    for ax, (title, runs) in zip(axes[:, 0], results.items()):
        for i, (name, res) in enumerate(runs.items()):
            w = _window(res.t, t_window)
            v = np.asarray(res.x)[w, s.index]
            label = name
            if bounds is not None:
                over = np.max(np.maximum(0.0, np.maximum(bounds[0] - v, v - bounds[1])), initial=0.0)
                label = f"{name} (exceeds by {float(over):.2g})"
            ax.plot(np.asarray(res.t)[w], v, color="0.4" if i == 0 else f"C{i - 1}",
                    lw=1.6 if i == 0 else 1.0, label=label)
        if bounds is not None:
            draw_bounds(ax, *bounds)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(s.label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def fig_emulation_summary(table: Any, metrics: Mapping[str, str], variant: str = "variant",
                          controller: str = "controller", ncols: int = 3) -> plt.Figure:
    """Grouped horizontal bars of a DataFrame, one row per run: one panel per measure, one bar per controller.

    ``metrics`` maps columns to axis labels; one group of bars per ``variant`` (table order, top to
    bottom), one bar per ``controller``, its value written beside it.
    """
    variants = list(dict.fromkeys(table[variant]))
    ctrls = list(dict.fromkeys(table[controller]))
    n = len(metrics)
    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    h_row = 0.19 * len(variants) * len(ctrls) + 1.0
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.9 * ncols + 2.2, h_row * nrows + 0.4), sharey=True,
                             squeeze=False)
    height = 0.8 / len(ctrls)
    y0 = np.arange(len(variants))[::-1].astype(float)
    for ax, (col, label) in zip(axes.flat, metrics.items()):
        vmax = float(np.nanmax(np.asarray(table[col], dtype=float))) if len(table) else 1.0
        for i, c in enumerate(ctrls):
            sub = table[table[controller] == c].set_index(variant)
            vals = np.array([float(sub[col].get(v, np.nan)) if v in sub.index else np.nan
                             for v in variants])
            y = y0 + 0.4 - height * (i + 0.5)
            ax.barh(y, np.nan_to_num(vals), height=height * 0.9, color=controller_style(c, i)["color"],
                    label=c)
            for yy, v in zip(y, vals):
                if np.isfinite(v):
                    ax.text(v + 0.01 * vmax, yy, f"{v:.3g}", va="center", fontsize=6.5)
        ax.set_xlim(0, 1.3 * vmax if vmax > 0 else 1.0)
        ax.set_xlabel(label, fontsize=8.5)
        ax.grid(alpha=0.3, axis="x")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_yticks(y0, variants, fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(ctrls), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / fig.get_figheight()))
    return fig


def fig_sensitivity(panels: Sequence[tuple[str, np.ndarray, Mapping[str, np.ndarray]]],
                    ylabel: str) -> plt.Figure:
    """A measure over swept settings: one panel per ``(xlabel, x (n,), {controller: y (n,)})``."""
    panels = list(panels)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 3.4), squeeze=False)
    for ax, (xlabel, x, lines) in zip(axes[0], panels):
        for i, (name, y) in enumerate(lines.items()):
            st = controller_style(name, i)
            ax.plot(np.asarray(x, dtype=float), np.asarray(y, dtype=float), marker="o", ms=4,
                    color=st["color"], ls=st.get("ls", "-"), label=name)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
