"""Figure of the discretization chapter: one-step errors and spectral radii of discrete models over ``Ts``.

Book chapter: ``book/03_discretization.ipynb``.
"""
from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np

from .style import BOUND_STYLE


def fig_discretization_error(Ts: np.ndarray, step_errors: Mapping[str, np.ndarray],
                             spectral_radius: Mapping[str, np.ndarray],
                             marks: Mapping[str, float] | None = None,
                             styles: Mapping[str, dict] | None = None) -> plt.Figure:
    """One-step errors (log-log) and spectral radii of ``A_d`` (limit 1 dotted) over ``Ts`` (s, drawn in ms).

    ``step_errors[label]`` and ``spectral_radius[label]`` have the shape of ``Ts``; ``marks``
    draws labelled vertical lines at these sampling times (s); ``styles[label]`` updates a curve's
    line keywords.
    """
    ms = 1e3 * np.asarray(Ts, dtype=float)
    styles = styles or {}
    fig, (ax_e, ax_r) = plt.subplots(1, 2, figsize=(10.5, 3.9))
    for i, (label, e) in enumerate(step_errors.items()):
        st = {"color": f"C{i}", "lw": 1.4, **styles.get(label, {})}
        ax_e.loglog(ms, np.asarray(e, dtype=float), label=label, **st)
    for i, (label, r) in enumerate(spectral_radius.items()):
        st = {"color": f"C{i + 4}", "lw": 1.4, **styles.get(label, {})}
        ax_r.plot(ms, np.asarray(r, dtype=float), label=label, **st)
    ax_r.axhline(1.0, **BOUND_STYLE)
    ax_r.set_ylim(min(1.0, *(float(np.min(r)) for r in spectral_radius.values())) - 0.02, 1.1)
    for j, (label, v) in enumerate((marks or {}).items()):
        for a in (ax_e, ax_r):
            a.axvline(1e3 * v, color=f"C{j + 7}", lw=1.0, ls="--", label=label if a is ax_r else None)
    ax_e.set_ylabel(r"one-step error $\|x^{k+1}_{pred} - x^{k+1}\|_\infty$")
    ax_r.set_ylabel(r"spectral radius of $A_d$")
    ax_r.set_xscale("log")
    for a in (ax_e, ax_r):
        a.set_xlabel(r"sampling time $T_s$ (ms)")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig
