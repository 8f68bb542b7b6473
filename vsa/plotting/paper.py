"""The paper's figures and the set of ``make figures``: Figs. 3-4, compressions, timing, tracking error.

Book chapter: ``book/08_reproduction.ipynb`` (first drawn in ``book/06_closed_loop.ipynb``; :func:`fig_error`
also in ``book/09_errata.ipynb``). Each takes ``results``, a mapping run label -> SimResult, overlaid.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from ..lab.metrics import rmse_deg
from .style import BOUND_STYLE, controller_style, expression_names, metadata, output_series, trajectory_panels

# The states of Fig. 3 besides the outputs: the wheel velocity. Fig. 4 draws the other states.
_FIG3_STATES = ("dzeta1",)


def _styles(results: Mapping[str, Any]) -> list[dict]:
    return [controller_style(name, i) for i, name in enumerate(results)]


def _two_columns(results: Mapping[str, Any], model: Any, quantities: list, row_height: float,
                 title: str) -> plt.Figure:
    nrows = -(-len(quantities) // 2)
    fig, _ = trajectory_panels(results, model, quantities, _styles(results), 2, (10, row_height * nrows))
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig3(results: Mapping[str, Any], model: Any) -> plt.Figure:
    """The paper's Fig. 3: the outputs with their reference, the wheel velocity and the currents."""
    extra = [s for s in _FIG3_STATES if s in model.state_names and s not in model.output_names]
    quantities = [*range(len(model.output_names)), *extra, *model.input_names]
    return _two_columns(results, model, quantities, 8 / 3, "Link, wheel and input currents (simulation)")


def fig4(results: Mapping[str, Any], model: Any) -> plt.Figure:
    """The paper's Fig. 4: the states :func:`fig3` does not draw (the actuator positions and velocities)."""
    skip = set(model.output_names) | set(_FIG3_STATES)
    quantities = [s for s in model.state_names if s not in skip]
    return _two_columns(results, model, quantities, 5.5 / 2, "Actuator positions and velocities (simulation)")


def fig_compressions(results: Mapping[str, Any], model: Any) -> plt.Figure:
    """The spring compressions (mm, the model's constraint expressions) of each run, with their bounds."""
    names = expression_names(model)
    fig, _ = trajectory_panels(results, model, names, _styles(results), len(names), (10, 3.2))
    fig.tight_layout()
    return fig


def fig_timing(results: Mapping[str, Any], Ts: float | None = None) -> plt.Figure:
    """Computation time per step (ms) over time, median in the legend, its histogram; ``Ts`` dotted."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    allt = np.concatenate([np.asarray(r.compute_time) for r in results.values()]) * 1e3
    bins = np.logspace(np.log10(max(allt.min(), 1e-3)), np.log10(allt.max()), 50)
    for i, (name, res) in enumerate(results.items()):
        color = controller_style(name, i)["color"]
        t_ms = np.asarray(res.compute_time) * 1e3
        axes[0].plot(res.t, t_ms, label=f"{name} (median {np.median(t_ms):.2f} ms)", color=color, lw=0.6)
        axes[1].hist(t_ms, bins=bins, histtype="step", color=color, lw=1.2, label=name)
    if Ts is not None:
        axes[0].axhline(Ts * 1e3, **BOUND_STYLE)
        axes[1].axvline(Ts * 1e3, **BOUND_STYLE)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("t (s)")
    axes[0].set_ylabel("computation time (ms)")
    axes[1].set_xscale("log")
    axes[1].set_xlabel("computation time (ms)")
    axes[1].set_ylabel("samples")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_error(results: Mapping[str, Any], model: Any = None) -> plt.Figure:
    """Tracking error ``y[:, 0] - r[:, 0]`` (deg) of each run over time, its RMSE in the legend."""
    s = output_series(metadata(model), 0)
    fig, ax = plt.subplots(figsize=(10, 3.2))
    for i, (name, res) in enumerate(results.items()):
        e = s.convert(np.asarray(res.y)[:, 0] - np.asarray(res.r)[:, 0])
        ax.plot(res.t, e, label=f"{name} (RMSE {rmse_deg(res):.2f}°)", **controller_style(name, i))
    ax.set_xlabel("t (s)")
    ax.set_ylabel(s.error_label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
