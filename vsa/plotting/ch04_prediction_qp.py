"""Figure of the prediction chapter: structure of the prediction matrices as heat maps.

Book chapter: ``book/04_prediction_qp.ipynb``.
"""
from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np


def fig_prediction_matrices(pred: Any) -> plt.Figure:
    """Heat maps ``log10 |entry|`` of ``H`` (eq. 13) and ``H_x`` (eq. 20), exact zeros white.

    ``pred`` is a :class:`vsa.core.prediction.Prediction`; thin lines mark the blocks.
    """
    n_p = pred.n_p
    n_x = pred.P_x.shape[1]
    n_u = pred.H.shape[1] // n_p
    n_y = pred.H.shape[0] // n_p
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), gridspec_kw=dict(width_ratios=[1, 1]))
    for ax, M, name, nrow in ((axes[0], pred.H, "H", n_y), (axes[1], pred.H_x, r"H_x", n_x)):
        with np.errstate(divide="ignore"):
            L = np.ma.masked_invalid(np.where(M == 0, np.nan, np.log10(np.abs(M))))
        im = ax.imshow(L, aspect="auto", interpolation="nearest", cmap="viridis")
        for c in range(n_u, M.shape[1], n_u):
            ax.axvline(c - 0.5, color="0.8", lw=0.3)
        for r_ in range(nrow, M.shape[0], nrow):
            ax.axhline(r_ - 0.5, color="0.8", lw=0.3)
        ax.set_title(rf"${name}$  {M.shape[0]}$\times${M.shape[1]}  (white: exact zeros)", fontsize=10)
        ax.set_xlabel(rf"column: input $u^{{k+j}}$, $j = 0 \ldots {n_p - 1}$ ({n_u} per block)")
        fig.colorbar(im, ax=ax, label=r"$\log_{10}|\mathrm{entry}|$", shrink=0.9)
    axes[0].set_ylabel(rf"row: output error $e^{{k+i}}$, $i = 0 \ldots {n_p - 1}$ ({n_y} per block)")
    axes[1].set_ylabel(rf"row: state $x^{{k+i}}$, $i = 0 \ldots {n_p}$ ({n_x} per block)")
    fig.tight_layout()
    return fig
