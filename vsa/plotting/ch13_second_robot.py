"""Figures of the "your own robot" chapter: the two-link VSA arm, its modes, its tuning, its closed loop.

Book chapter: ``book/13_second_robot.ipynb``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from .style import (
    BOUND_STYLE,
    REFERENCE_STYLE,
    draw_bounds,
    expression_names,
    label_time_grid,
    output_series,
    quantity_bounds,
    quantity_series,
    quantity_values,
    reference_symbol,
)


def fig_arm_poses(model: Any, states: Mapping[str, np.ndarray]) -> plt.Figure:
    """The arm as a stick figure (m, gravity down) in the poses ``states[label]`` (n_x,)."""
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    for i, (label, x) in enumerate(states.items()):
        pts = model.joint_positions(np.asarray(x, dtype=float))
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=f"C{i}", lw=3, ms=6, label=label, solid_capstyle="round")
    reach = model.params.L1 + model.params.L2
    ax.plot(0, 0, "s", color="k", ms=11, zorder=5)
    ax.annotate("VSA shoulder\n(2 NEEs, 2 motors)", (0, 0), (0.03, 0.05), fontsize=8)
    ax.annotate("", (0.0, -0.75 * reach), (0.0, -0.45 * reach),
                arrowprops=dict(arrowstyle="->", color="0.4"))
    ax.text(0.01, -0.62 * reach, "g", color="0.4")
    ax.set_xlim(-1.1 * reach, 1.1 * reach)
    ax.set_ylim(-1.1 * reach, 0.6 * reach)
    ax.set_aspect(1.0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("The two-link arm (elbow: direct-drive motor)")
    fig.tight_layout()
    return fig


def fig_holding_region(model: Any, psi1_deg: np.ndarray, psi2_deg: np.ndarray,
                       path_deg: np.ndarray | None = None, delta_min: float | None = None) -> plt.Figure:
    """The poses (deg) where :meth:`~vsa.lab.robots.VSAArmModel.equilibrium` holds the arm still, in green.

    ``psi1_deg`` (n1,) and ``psi2_deg`` (n2,) span the grid; ``path_deg`` (N, 2) is overlaid;
    ``delta_min`` (m) goes to ``equilibrium`` (default the model's ``delta0``).
    """
    a1, a2 = np.asarray(psi1_deg, float), np.asarray(psi2_deg, float)
    ok = np.zeros((a2.size, a1.size), dtype=bool)
    for j, p2 in enumerate(np.deg2rad(a2)):
        for i, p1 in enumerate(np.deg2rad(a1)):
            try:
                model.equilibrium(float(p1), float(p2), delta_min=delta_min)
                ok[j, i] = True
            except ValueError:
                pass
    colours = ("0.88", "#6fbf73")
    fig, ax = plt.subplots(figsize=(6.8, 3.9))
    ax.pcolormesh(a1, a2, ok.astype(float), shading="nearest", cmap=ListedColormap(colours), vmin=0, vmax=1)
    handles = [Patch(color=colours[1], label="can be held"), Patch(color=colours[0], label="cannot")]
    if path_deg is not None:
        path = np.asarray(path_deg, float)
        handles += ax.plot(path[:, 0], path[:, 1], color="k", lw=1.5, label="reference")
    ax.legend(handles=handles, fontsize=8, loc="upper right", framealpha=0.9)
    ax.set_xlabel(r"shoulder $\psi_1$ (deg)")
    ax.set_ylabel(r"elbow $\psi_2$ (deg)")
    ax.set_title("Poses in which the arm can be held still")
    fig.tight_layout()
    return fig


def fig_modes(eigenvalues: np.ndarray, Ts: float | None = None, bound: float = 0.25) -> plt.Figure:
    """Eigenvalues (1/s) of the linearized arm, the circle ``|lambda| Ts = bound`` if ``Ts`` (s) is given."""
    ev = np.asarray(eigenvalues, dtype=complex)
    fig, ax = plt.subplots(figsize=(5.4, 4.2))
    ax.plot(ev.real, ev.imag, "x", ms=9, mew=2, color="C0", label=r"eigenvalues of $A_c$")
    if Ts is not None:
        r = bound / Ts
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(r * np.cos(th), r * np.sin(th), **BOUND_STYLE,
                label=rf"$|\lambda|\,T_s = {bound:.2f}$ at $T_s$ = {1e3 * Ts:g} ms")
    ax.axhline(0, color="0.6", lw=0.6)
    ax.axvline(0, color="0.6", lw=0.6)
    ax.set_xlabel(r"Re $\lambda$ (1/s)")
    ax.set_ylabel(r"Im $\lambda$ (1/s)")
    ax.set_aspect(1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig


def fig_tuning_curves(x: Sequence[float], curves: Mapping[str, Sequence[float]], xlabel: str,
                      chosen: float | None = None, logx: bool = False) -> plt.Figure:
    """A one-parameter tuning study: one panel per measure ``curves[label]`` over ``x``, ``chosen`` marked."""
    n = len(curves)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.2), squeeze=False)
    for ax, (label, y) in zip(axes[0], curves.items()):
        ax.plot(x, y, "o-", color="C0")
        if chosen is not None:
            ax.axvline(chosen, **BOUND_STYLE)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _overlay(ax: Any, result: Any, model: Any, names: tuple[str, ...], what: str, ncol: int = 1) -> None:
    """Named quantities of one run on one panel (colours C0, C1, ...), the bounds of the first dotted."""
    series = [quantity_series(model, name) for name in names]
    for j, (s, where) in enumerate(series):
        ax.plot(result.t, s.convert(quantity_values(model, result, where)[:, s.index]), color=f"C{j}", lw=1.0,
                label=s.symbol)
    b = quantity_bounds(model, names[0])
    if b is not None:
        draw_bounds(ax, *b, series[0][0].scale)
    ax.set_ylabel(f"{what} ({series[0][0].unit})")
    ax.legend(fontsize=8, ncol=ncol)


def fig_arm_closed_loop(result: Any, model: Any) -> plt.Figure:
    """The arm's closed loop: both joints with their references (deg), currents, compressions, motors."""
    fig, axes = plt.subplots(3, 2, figsize=(10, 7.2), sharex=True, squeeze=False)
    ax = axes.ravel()
    for a, name in zip(ax[:2], ("psi1", "psi2")):
        k = model.output_names.index(name)
        s = output_series(model, k)
        a.plot(result.t, s.convert(np.asarray(result.r)[:, k]), **REFERENCE_STYLE,
               label=reference_symbol(s.symbol))
        a.plot(result.t, s.convert(np.asarray(result.y)[:, k]), color="C0", lw=1.2, label=s.symbol)
        a.set_ylabel(s.label)
        a.legend(fontsize=8)
    _overlay(ax[2], result, model, model.input_names, "currents", ncol=3)
    _overlay(ax[3], result, model, expression_names(model), "compression")
    _overlay(ax[4], result, model, ("dtheta1", "dtheta2"), "motor speed")
    _overlay(ax[5], result, model, ("theta1", "theta2"), "motor angle")
    for a in ax:
        a.grid(alpha=0.3)
    label_time_grid(axes, 6)
    fig.tight_layout()
    return fig
