"""Figures of the closed-loop chapter: the reference, stage times of a controller, constraint activity.

Book chapter: ``book/06_closed_loop.ipynb``.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap

from .ch01_model import holding_angles
from .style import BOUND_STYLE, metadata, output_series, reference_symbol


def fig_reference(reference: Any, model: Any = None) -> plt.Figure:
    """The reference's position (deg) and velocity (rad/s), ``reference.r[:, :2]``, over time.

    Given a model, the band of link angles around hanging where the springs hold the link at rest
    (where :meth:`~vsa.core.model.VSAModel.equilibrium` succeeds, scanned every 0.25 deg) is shaded.
    """
    pos, vel = output_series(metadata(model), 0), output_series(metadata(model), 1)
    pos_ref, vel_ref = reference_symbol(pos.symbol), reference_symbol(vel.symbol)
    fig, (ax_p, ax_v) = plt.subplots(2, 1, figsize=(10, 5), sharex=True,
                                     gridspec_kw=dict(height_ratios=[1.6, 1]))
    r = np.asarray(reference.r)
    ax_p.plot(reference.t, pos.convert(r[:, 0]), color="C0", lw=1.4, label=pos_ref)
    ax_v.plot(reference.t, vel.convert(r[:, 1]), color="C1", lw=1.1,
              label=f"{vel_ref} (numerical derivative)")
    if model is not None:
        psi = np.arange(-180.0, 0.125, 0.25)
        held = psi[holding_angles(model, psi)]
        if held.size:
            ax_p.axhspan(held.min(), held.max(), color="0.93", zorder=0,
                         label=f"springs hold the link at rest: [{held.min():.1f}, {held.max():.1f}]°")
            for b in (held.min(), held.max()):
                ax_p.axhline(b, **BOUND_STYLE)
    ax_p.axhline(-90.0, color="0.6", lw=0.8, ls="--")
    ax_p.set_ylabel(f"{pos_ref} ({pos.unit})")
    ax_v.set_ylabel(f"{vel_ref} ({vel.unit})")
    ax_v.set_xlabel("t (s)")
    for a in (ax_p, ax_v):
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def fig_stage_times(t: np.ndarray, times: Mapping[str, np.ndarray], iterations: np.ndarray | None = None,
                    Ts: float | None = None) -> plt.Figure:
    """Seconds per sample ``times[stage]`` (N,) of each stage: box plots and time series (ms), QP iterations.

    Boxes: quartiles, whiskers 5th-95th percentile, the median (ms) above each; ``Ts`` dotted.
    """
    n_ax = 3 if iterations is not None else 2
    fig, axes = plt.subplots(1, n_ax, figsize=(4.4 * n_ax, 3.8),
                             gridspec_kw=dict(width_ratios=[1, 1.4, 1][:n_ax]))
    names = list(times)
    data = [1e3 * np.asarray(times[n], dtype=float) for n in names]
    ax = axes[0]
    ax.boxplot(data, whis=(5, 95), showfliers=False, widths=0.6)
    ax.set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
    ax.set_yscale("log")
    top = max(np.percentile(d, 95) for d in data)
    for i, d in enumerate(data):
        ax.text(i + 1, top * 1.6, f"{np.median(d):.3f}", ha="center", fontsize=7)
    ax.set_ylim(top=top * 4)
    ax.set_ylabel("time per sample (ms)")
    ax.set_title("median (ms) above each box", fontsize=9)
    for i, (n, d) in enumerate(zip(names, data)):
        axes[1].plot(t, d, lw=0.6, color=f"C{i}", label=n)
    axes[1].set_yscale("log")
    axes[1].set_xlabel("t (s)")
    axes[1].set_ylabel("time (ms)")
    axes[1].legend(fontsize=7, ncol=3, loc="upper right")
    if Ts is not None:
        for a in axes[:2]:
            a.axhline(1e3 * Ts, **BOUND_STYLE)
    if iterations is not None:
        it = np.asarray(iterations)
        axes[2].plot(t, it, lw=0.6, color="C5")
        axes[2].set_xlabel("t (s)")
        axes[2].set_ylabel("QP iterations")
        axes[2].set_title(f"median {np.median(it):.0f}, max {it.max():.0f}", fontsize=9)
    for a in axes:
        a.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def fig_constraint_activity(t: np.ndarray, activity: Mapping[str, np.ndarray]) -> plt.Figure:
    """When each quantity is at its bound: ``activity[name]`` (N,) is -1 (lower, blue), 0, +1 (upper, red)."""
    names = list(activity)
    M = np.array([np.asarray(activity[n], dtype=float) for n in names])
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0] if t.size > 1 else 1.0
    fig, ax = plt.subplots(figsize=(10, 0.42 * len(names) + 1.3))
    ax.imshow(M, aspect="auto", interpolation="nearest", vmin=-1, vmax=1,
              cmap=ListedColormap(["C0", "white", "C3"]),
              extent=(t[0] - dt / 2, t[-1] + dt / 2, len(names) - 0.5, -0.5))
    labels = [f"{n}  ({100 * np.mean(M[i] < 0):.1f}% lo, {100 * np.mean(M[i] > 0):.1f}% hi)"
              for i, n in enumerate(names)]
    ax.set_yticks(range(len(names)), labels, fontsize=8)
    for i in range(1, len(names)):
        ax.axhline(i - 0.5, color="0.85", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_title("at the lower bound (blue) / upper bound (red)", fontsize=9)
    fig.tight_layout()
    return fig
