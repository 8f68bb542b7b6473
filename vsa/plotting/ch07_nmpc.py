"""Figures of the NMPC chapter: prediction errors of models over one horizon, solver iterations.

Book chapter: ``book/07_nmpc.ipynb`` (also ``book/07a_nmpc_solver_details.ipynb``, ``book/09_errata.ipynb``).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from .style import BOUND_STYLE, metadata, output_series, reference_symbol, state_series


def fig_prediction_error(t: np.ndarray, predictions: Mapping[str, np.ndarray], model: Any,
                         truth: str = "plant",
                         states: tuple[str, ...] = ("psi1", "dpsi1", "dtheta1")) -> plt.Figure:
    """``prediction - predictions[truth]`` (N+1, n_x) of each model over one horizon ``t`` (s, drawn in ms).

    One panel per name of ``states`` (an output angle in degrees); the largest error in the legend.
    """
    X = np.asarray(predictions[truth], dtype=float)
    series = [state_series(model, s) for s in states]
    fig, axes = plt.subplots(1, len(states), figsize=(4.2 * len(states), 3.6), squeeze=False)
    axes = axes.ravel()
    for i, (name, P) in enumerate((k, v) for k, v in predictions.items() if k != truth):
        E = np.asarray(P, dtype=float) - X
        for a, s in zip(axes, series):
            e = s.convert(E[:, s.index])
            a.plot(1e3 * np.asarray(t), e, marker=".", ms=3, lw=1.1, color=f"C{i}",
                   label=f"{name} (max {np.max(np.abs(e)):.3g})")
    for a, s in zip(axes, series):
        a.axhline(0.0, color="0.5", lw=0.7)
        a.set_xlabel("prediction time (ms)")
        a.set_ylabel(s.labelled("error"))
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("prediction minus nonlinear plant over one horizon", fontsize=10)
    fig.tight_layout()
    return fig


def fig_solver_iterations(t: np.ndarray, iterations: Mapping[str, np.ndarray],
                          reference: np.ndarray | None = None, limit: float | None = None,
                          ylabel: str = "solver iterations per sample", model: Any = None) -> plt.Figure:
    """Iterations per sample ``iterations[name]`` (N,) median and max in the legend; ``limit`` dotted.

    ``reference`` (N,), the first output's reference (rad), is drawn in degrees in a panel above.
    """
    t = np.asarray(t, dtype=float)
    if reference is not None:
        ref = output_series(metadata(model), 0)
        fig, (ax_r, ax) = plt.subplots(2, 1, figsize=(10, 4.8), sharex=True,
                                       gridspec_kw=dict(height_ratios=[1, 2]))
        ax_r.plot(t, ref.convert(reference), color="0.4", lw=1.2)
        ax_r.set_ylabel(f"{reference_symbol(ref.symbol)} ({ref.unit})")
        ax_r.grid(alpha=0.3)
    else:
        fig, ax = plt.subplots(figsize=(10, 3.4))
    for i, (name, it) in enumerate(iterations.items()):
        it = np.asarray(it)
        ax.step(t, it, where="post", lw=0.9, color=f"C{i}",
                label=f"{name} (median {np.median(it):.0f}, max {it.max():.0f})")
    if limit is not None:
        ax.axhline(limit, **BOUND_STYLE)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig
