"""Figures of the reproduction chapter besides the paper's: the stage split of the time, input variation.

Book chapter: ``book/08_reproduction.ipynb`` (the paper's figures are in :mod:`vsa.plotting.paper`).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from ..lab.metrics import total_variation
from .style import controller_style, input_series


def fig_stage_split(splits: Mapping[str, Mapping[str, np.ndarray]], total: str = "total") -> plt.Figure:
    """Mean time per sample (ms) of each controller, one stacked bar split into its stages (N,) of seconds.

    The same stage has the same colour in every bar; the part of ``total`` no stage accounts for is
    ``"other"``; a stage without finite values (NaN: not run) is left out, NaN samples ignored.
    """
    recorded = {}
    for n, s in splits.items():
        arrays = {k: np.asarray(v, dtype=float) for k, v in s.items()}
        recorded[n] = {k: v for k, v in arrays.items() if np.isfinite(v).any()}
    stages = list(dict.fromkeys(k for s in recorded.values() for k in s if k != total))
    colors = {k: f"C{i}" for i, k in enumerate(stages + ["other"])}
    means = {}
    for n, s in recorded.items():
        m = {k: 1e3 * float(np.nanmean(v)) for k, v in s.items() if k != total}
        if total in s:
            m["other"] = max(1e3 * float(np.nanmean(s[total])) - sum(m.values()), 0.0)
        means[n] = m
    widest = max(sum(m.values()) for m in means.values())
    fig, ax = plt.subplots(figsize=(10, 0.8 * len(splits) + 1.6))
    seen = set()
    for j, n in enumerate(splits):
        left = 0.0
        for k, w in means[n].items():
            ax.barh(j, w, left=left, color=colors[k], edgecolor="white", label=None if k in seen else k)
            seen.add(k)
            if w >= 0.04 * widest:
                ax.text(left + w / 2, j, f"{w:.3f}", ha="center", va="center", fontsize=7)
            left += w
        ax.text(left + 0.01 * widest, j, f"{left:.3f} ms", va="center", fontsize=8)
    ax.set_yticks(range(len(splits)), list(splits))
    ax.invert_yaxis()
    ax.set_xlim(0, widest * 1.15)
    ax.set_xlabel("mean computation time per sample (ms)")
    ax.legend(fontsize=8, ncol=min(len(seen), 6), loc="lower center", bbox_to_anchor=(0.5, 1.0),
              frameon=False)
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def fig_input_variation(results: Mapping[str, Any], model: Any, step_deg: float = 1.0) -> plt.Figure:
    """Cumulative ``sum |u^j - u^(j-1)|`` of each input over each run, the total in the legend.

    The steps of the first run's reference (a change above ``step_deg`` deg in one sample) are dotted.
    """
    series = [input_series(model, n) for n in model.input_names]
    fig, axes = plt.subplots(1, len(series), figsize=(4.0 * len(series), 3.4), sharex=True, squeeze=False)
    axes = axes[0]
    first = next(iter(results.values()))
    jumps = first.t[1:][np.abs(np.diff(np.asarray(first.r)[:, 0])) > np.deg2rad(step_deg)]
    for i, (name, res) in enumerate(results.items()):
        u = np.asarray(res.u, dtype=float)
        cum = np.concatenate([np.zeros((1, u.shape[1])), np.cumsum(np.abs(np.diff(u, axis=0)), axis=0)])
        tv = total_variation(u)
        for a, s in zip(axes, series):
            a.plot(res.t, cum[:, s.index], label=f"{name} ({tv[s.index]:.1f} {s.unit})",
                   **controller_style(name, i))
    for a, n in zip(axes, model.input_names):
        for tj in jumps:
            a.axvline(tj, color="0.6", lw=0.7, ls=":")
        a.set_title(n, fontsize=10)
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper left")
    units = {s.unit for s in series}
    axes[0].set_ylabel(r"cumulative $\sum |\Delta u|$" + (f" ({units.pop()})" if len(units) == 1 else ""))
    fig.suptitle("total variation of the inputs (dotted: steps of the reference)", fontsize=10)
    fig.tight_layout()
    return fig
