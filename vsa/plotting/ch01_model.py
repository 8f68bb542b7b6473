"""Figures of the model chapter: the elastic elements, where the springs hold the link, open-loop runs.

Book chapter: ``book/01_model.ipynb`` (also ``book/00_introduction.ipynb``, ``book/02_linearization.ipynb``,
``book/09_errata.ipynb``).
"""
from __future__ import annotations

from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from .style import BOUND_STYLE, trajectory_panels


def holding_angles(model: Any, psi_deg: np.ndarray) -> np.ndarray:
    """Which link angles ``psi_deg`` (deg) :meth:`~vsa.core.model.VSAModel.equilibrium` can hold at rest."""
    ok = []
    for a in np.asarray(psi_deg, dtype=float):
        try:
            model.equilibrium(np.deg2rad(a))
            ok.append(True)
        except ValueError:
            ok.append(False)
    return np.array(ok, dtype=bool)


def fig_nee(model: Any) -> plt.Figure:
    """Tension (N) and stiffness (N/mm) of the two NEEs over the compression (mm), allowed range shaded."""
    lo, hi = model.constraints.compression or (0.0, 0.035)
    delta = np.linspace(0.0, 1.15 * hi, 300)
    both = np.column_stack([delta, delta])      # the same compressions for NEE 1 and NEE 2
    T = model.nee_tension(both)
    k = model.nee_stiffness(both)
    fig, (ax_t, ax_k) = plt.subplots(1, 2, figsize=(9, 3.4))
    for i in range(2):
        ax_t.plot(1e3 * delta, T[:, i], label=f"NEE {i + 1}")
        ax_k.plot(1e3 * delta, 1e-3 * k[:, i], label=f"NEE {i + 1}")
    for ax in (ax_t, ax_k):
        ax.axvspan(1e3 * lo, 1e3 * hi, color="0.92", zorder=0)
        ax.set_xlabel(r"compression $\delta$ (mm)")
        ax.legend(loc="upper left")
        ax.grid(alpha=0.3)
    ax_t.set_ylabel(r"tension $T = \alpha\delta^2 + \beta\delta$ (N)")
    ax_k.set_ylabel(r"stiffness $dT/d\delta$ (N/mm)")
    fig.suptitle("The two nonlinear elastic elements (grey: allowed range)")
    fig.tight_layout()
    return fig


def fig_holding_torque(model: Any, psi_deg: np.ndarray | None = None) -> plt.Figure:
    """Gravity torque over the link angle against the band of spring torques inside the compression bounds.

    The angles ``psi_deg`` (deg, default every 5 deg) are marked where
    :meth:`~vsa.core.model.VSAModel.equilibrium` finds a rest state (dots) or raises (crosses).
    """
    p = model.params
    lo, hi = model.constraints.compression or (0.0, 0.035)
    psi_deg = np.arange(-180.0, 180.1, 5.0) if psi_deg is None else np.asarray(psi_deg, float)
    psi = np.linspace(-180.0, 180.0, 721)
    tau_hi = model.max_holding_torque()
    tau_lo = p.rho * (model.nee_tension([lo, 0.0])[0] - model.nee_tension([0.0, hi])[1])
    held = holding_angles(model, psi_deg)
    ok, bad = psi_deg[held], psi_deg[~held]

    def g(a: np.ndarray) -> np.ndarray:
        return p.gravity_moment * np.cos(np.deg2rad(a))

    fig, ax = plt.subplots(figsize=(9, 3.8))
    ax.axhspan(tau_lo, tau_hi, color="0.88", zorder=0,
               label=rf"spring torque $\rho(T_1-T_2)$ reachable in bounds "
                     rf"[{tau_lo:.2f}, {tau_hi:.2f}] N m")
    ax.plot(psi, g(psi), color="C0", lw=1.5,
            label=r"gravity torque $g(m_1^l L_{c,1}^l + m_1^w L_{c,1}^w)\cos\psi_1$")
    if ok.size:
        ax.plot(ok, g(ok), "o", color="C2", ms=4, label="equilibrium() finds a rest state")
    if bad.size:
        ax.plot(bad, g(bad), "x", color="C3", ms=5, label="equilibrium() raises")
    for a, txt in ((-90.0, "hanging"), (90.0, "upright")):
        ax.axvline(a, **BOUND_STYLE)
        ax.text(a + 2, 0.93 * p.gravity_moment, txt, fontsize=8)
    ax.set_xlim(-180, 180)
    ax.set_xticks(np.arange(-180, 181, 45))
    ax.set_xlabel(r"link angle $\psi_1$ (deg)")
    ax.set_ylabel("torque (N m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=2, fontsize=8)
    ax.set_title("Rest is possible only where the gravity curve lies inside the grey band")
    fig.tight_layout()
    return fig


def fig_open_loop(t: np.ndarray, runs: Mapping[str, np.ndarray], model: Any,
                  states: tuple[str, ...] = ("psi1",), styles: Mapping[str, dict] | None = None,
                  title: str | None = None) -> plt.Figure:
    """State trajectories ``runs[label]`` (N, n_x) over ``t`` (N,), one panel per name of ``states``.

    A name is a state (an output angle in degrees) or a constraint expression (a compression,
    in mm); bounds dotted. ``styles[label]`` updates the line keywords of a run (default colour C{i}).
    """
    styles = styles or {}
    ncols = 1 if len(states) == 1 else 2
    line_styles = [{"color": f"C{i}", "lw": 1.2, **styles.get(label, {})} for i, label in enumerate(runs)]
    runs = {label: SimpleNamespace(t=t, x=np.asarray(X, dtype=float)) for label, X in runs.items()}
    fig, _ = trajectory_panels(runs, model, states, line_styles, ncols,
                               (10 if ncols == 2 else 8, 2.7 * -(-len(states) // ncols) + 0.6))
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
