"""Figure of the increments chapter: steady-state offset of a step hold under two cost functions.

Book chapter: ``book/05_increments_constraints.ipynb``.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from .style import REFERENCE_STYLE, input_series, metadata, output_series, reference_symbol


def fig_steady_state_offset(results: Mapping[str, Any], t_from: float | None = None,
                            model: Any = None) -> plt.Figure:
    """The first output with its reference, its error (log scale, from ``t_from`` s) and the first two inputs.

    A steady-state offset shows as a flat line in the middle panel (the error, floored at 1e-12).
    """
    meta = metadata(model)
    out = output_series(meta, 0)
    i1, i2 = (input_series(meta, name) for name in meta.input_names[:2])
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    first = next(iter(results.values()))
    axes[0].plot(first.t, out.convert(np.asarray(first.r)[:, 0]), label="reference", **REFERENCE_STYLE)
    for i, (name, res) in enumerate(results.items()):
        col = f"C{i}"
        y, r, u = np.asarray(res.y), np.asarray(res.r), np.asarray(res.u)
        axes[0].plot(res.t, out.convert(y[:, 0]), color=col, lw=1.1, label=name)
        sel = np.ones(res.t.size, bool) if t_from is None else res.t >= t_from
        err = np.abs(out.convert(y[sel, 0] - r[sel, 0]))
        axes[1].plot(res.t[sel], np.maximum(err, 1e-12), color=col, lw=1.1, label=name)
        axes[2].plot(res.t, u[:, i1.index], color=col, lw=1.1)
        axes[2].plot(res.t, u[:, i2.index], color=col, lw=1.1, ls="--")
    axes[1].set_yscale("log")
    axes[0].set_ylabel(out.label)
    axes[1].set_ylabel(f"$|{out.symbol[1:-1]} - {reference_symbol(out.symbol)[1:-1]}|$ ({out.unit})")
    if i1.unit == i2.unit:
        axes[2].set_ylabel(f"{i1.symbol} (solid), {i2.symbol} (dashed) ({i1.unit})")
    else:
        axes[2].set_ylabel(f"{i1.label} (solid), {i2.label} (dashed)")
    axes[2].set_xlabel("t (s)")
    for a in axes:
        a.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig
