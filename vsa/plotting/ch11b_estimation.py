"""Figures of the estimation chapter: the filter's augmented model, its consistency, offset-free tracking.

Book chapter: ``book/11b_estimation.ipynb``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.patches import Rectangle

from .style import BOUND_STYLE, metadata, output_series


def fig_augmented_model(A: np.ndarray, H: np.ndarray, names: Sequence[str],
                        meas_names: Sequence[str], n_x: int) -> plt.Figure:
    """The filter's augmented state matrix ``A`` (n_aug, n_aug) and measurement matrix ``H`` (n_meas, n_aug).

    ``|A|`` on a log colour scale, exact zeros blank, the model's ``n_x`` x ``n_x`` block outlined;
    ``names`` label the filter state, ``meas_names`` the encoders.
    """
    A = np.asarray(A, dtype=float)
    H = np.asarray(H, dtype=float)
    n = A.shape[0]
    mag = np.ma.masked_equal(np.abs(A), 0.0)
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.6),
                                 gridspec_kw=dict(width_ratios=[n, max(n * 0.75, H.shape[0] * 1.5)]))
    norm = LogNorm(vmin=max(float(mag.min()), 1e-12), vmax=max(float(mag.max()), 1e-12)) \
        if mag.count() else None
    cmap = plt.get_cmap("viridis")
    im = a0.imshow(mag, cmap=cmap, norm=norm)
    for (i, j), v in np.ndenumerate(A):
        if v != 0.0:
            r, g, b, _ = cmap(float(norm(abs(v))) if norm is not None else 0.5)
            a0.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=6.5,
                    color="k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w")
    a0.add_patch(Rectangle((-0.5, -0.5), n_x, n_x, fill=False, lw=2.0, ec="C3"))
    a0.text(n_x - 0.5, -0.7, "the controller's model block", ha="right", va="bottom", color="C3",
            fontsize=8)
    a0.set_xticks(range(n), names, rotation=60, fontsize=8)
    a0.set_yticks(range(n), [f"{s}'" for s in names], fontsize=8)
    a0.set_title(r"$|A|$ of the filter state (blank: exact zero)", fontsize=10, pad=16)
    fig.colorbar(im, ax=a0, fraction=0.046, pad=0.02)
    a1.imshow(np.ma.masked_equal(H, 0.0), cmap="Greys", vmin=0.0, vmax=2.0 * max(1.0, np.abs(H).max()))
    for (i, j), v in np.ndenumerate(H):
        if v != 0.0:
            a1.text(j, i, f"{v:g}", ha="center", va="center", fontsize=8)
    a1.set_xticks(range(n), names, rotation=60, fontsize=8)
    a1.set_yticks(range(H.shape[0]), [f"y: {s}" for s in meas_names], fontsize=8)
    a1.set_title(r"$H$: the encoder readings", fontsize=10, pad=16)
    for a in (a0, a1):
        a.set_xticks(np.arange(-0.5, n, 1.0), minor=True)
        a.grid(which="minor", color="0.85", lw=0.5)
        a.tick_params(which="minor", length=0)
    fig.tight_layout()
    return fig


def fig_consistency(k: np.ndarray, nees: Mapping[str, np.ndarray], nees_band: tuple[float, float],
                    nis: Mapping[str, np.ndarray] | None = None,
                    nis_band: tuple[float, float] | None = None) -> plt.Figure:
    """Averaged NEES (and NIS) of a Monte Carlo of the filter over ``k`` (N,) against their bands, shaded.

    ``nees[label]`` (N,) per line, ``nees_band = (lo, hi)``, likewise ``nis``; each label gives the
    share of samples inside its band.
    """
    panels = [("averaged NEES", nees, nees_band)]
    if nis is not None:
        panels.append(("averaged NIS", nis, nis_band))
    k = np.asarray(k, dtype=float)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.4), squeeze=False)
    for ax, (title, series, band) in zip(axes[0], panels):
        lo, hi = (float(b) for b in band)
        ax.axhspan(lo, hi, color="0.85", label=f"95 % band {lo:.2f}–{hi:.2f}")
        for i, (name, v) in enumerate(series.items()):
            v = np.asarray(v, dtype=float)
            inside = float(np.mean((v >= lo) & (v <= hi)))
            ax.plot(k, v, color=f"C{i}", lw=1.0, label=f"{name} ({100 * inside:.0f}% inside)")
        ax.set_xlabel("sample k")
        ax.set_ylabel(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="upper right")
    fig.tight_layout()
    return fig


def fig_offset_free(results: Mapping[str, Mapping[str, Any]], settle: float = 0.5,
                    true_disturbance: Mapping[str, float] | None = None,
                    model: Any = None) -> plt.Figure:
    """Tracking errors (deg) of runs ``results[case][variant]`` under a constant model error, and estimates.

    Bottom: the estimated link torque ``disturbance_est[:, 0]`` (N m) of the runs whose estimator has
    an input disturbance, ``true_disturbance[case]`` dashed. The legend gives the mean absolute error
    over the last ``settle`` s (shaded); the error axis is zoomed on the last three quarters.
    """
    s = output_series(metadata(model), 0)
    cases = list(results)
    fig, axes = plt.subplots(2, len(cases), figsize=(5.4 * len(cases), 5.6), sharex="col",
                             squeeze=False, gridspec_kw=dict(height_ratios=[1.5, 1]))
    for col, case in enumerate(cases):
        a0, a1 = axes[0, col], axes[1, col]
        a0.axhline(0.0, color="0.55", lw=0.8)
        t_end, lo, hi = 0.0, 0.0, 0.0
        for i, (name, res) in enumerate(results[case].items()):
            t = np.asarray(res.t, dtype=float)
            t_end = max(t_end, float(t[-1]))
            e = s.convert(np.asarray(res.y)[:, 0] - np.asarray(res.r)[:, 0])
            last = t >= t[-1] - settle - 1e-9
            late = e[t >= t[0] + 0.25 * (t[-1] - t[0])]
            lo, hi = min(lo, float(late.min())), max(hi, float(late.max()))
            a0.plot(t, e, color=f"C{i}", lw=1.1, label=f"{name} (steady {np.mean(np.abs(e[last])):.3f}°)")
            if res.meta.get("estimator", {}).get("disturbance") == "input":
                a1.plot(t, np.asarray(res.disturbance_est)[:, 0], color=f"C{i}", lw=1.1, label=name)
        pad = 0.15 * (hi - lo) if hi > lo else 1.0
        a0.set_ylim(lo - pad, hi + pad)
        a0.axvspan(t_end - settle, t_end, color="0.92", zorder=0)
        if true_disturbance is not None and case in true_disturbance:
            a1.axhline(true_disturbance[case], **{**BOUND_STYLE, "ls": "--"}, label="true")
        a0.set_title(case, fontsize=10)
        a0.set_ylabel(s.error_label)
        a1.set_ylabel("estimated link torque (N m)")
        a1.set_xlabel("t (s)")
        for a in (a0, a1):
            a.grid(alpha=0.3)
            if a.get_legend_handles_labels()[0]:
                a.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig
