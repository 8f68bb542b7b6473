"""Figure of the linearization chapter: error of the affine model over the distance from the operating point.

Book chapter: ``book/02_linearization.ipynb``.
"""
from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np


def fig_linearization_error(distance: np.ndarray, errors: Mapping[str, np.ndarray],
                            xlabel: str = "distance from the operating point",
                            ylabel: str = r"$\|F(x, u) - (A_c x + B_c u + \mathcal{K})\|_2$",
                            vlines: Mapping[str, float] | None = None) -> plt.Figure:
    """Errors ``errors[label]`` (n,) over ``distance`` (n,), log-log, a slope-2 guide through the first curve.

    ``vlines`` draws labelled vertical lines at these distances (e.g. where a tendon goes slack).
    """
    distance = np.asarray(distance, dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 4))
    for i, (label, e) in enumerate(errors.items()):
        ax.loglog(distance, np.asarray(e, dtype=float), "-", color=f"C{i}", lw=1.4, label=label)
    first = np.asarray(next(iter(errors.values()), [0.0]), dtype=float)
    if first[0] > 0:
        ax.loglog(distance, first[0] * (distance / distance[0])**2, color="0.4", lw=0.9, ls=":",
                  label="slope 2 (second order)")
    for j, (label, v) in enumerate((vlines or {}).items()):
        ax.axvline(v, color=f"C{j + 5}", lw=1.0, ls="--", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
