"""The tuning chapter's interactive panel: sliders for Q, R, Ts and the horizon over a short SLMPC run.

Book chapter: ``book/14_tuning.ipynb`` (the sliders need a live Jupyter kernel and ``ipywidgets``).
"""
from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from ..core.model import VSAModel
from ..core.slmpc import SLMPC
from ..lab.metrics import rmse_deg, summarize
from ..lab.reference import paper_reference
from ..lab.simulate import SimResult, simulate
from .style import REFERENCE_STYLE, draw_bounds, input_series, output_series


def fig_tuning(result: Any, model: Any, title: str = "") -> plt.Figure:
    """Compact plot of one run: the first output (deg) with its reference, the inputs with their bounds."""
    out = output_series(model, 0)
    inputs = [input_series(model, n) for n in model.input_names]
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a0.plot(result.t, out.convert(np.asarray(result.r)[:, 0]), label="reference", **REFERENCE_STYLE)
    a0.plot(result.t, out.convert(np.asarray(result.y)[:, 0]), color="C0", label="SLMPC")
    a0.set_ylabel(out.label)
    a0.legend(fontsize=8)
    u = np.asarray(result.u)
    for name, s in zip(model.input_names, inputs):
        a1.plot(result.t, u[:, s.index], lw=1, label=name)
    for s in inputs:
        draw_bounds(a1, model.u_lower[s.index], model.u_upper[s.index])
    units = {s.unit for s in inputs}
    a1.set_ylabel("current (A)" if units == {"A"} else "inputs (" + ", ".join(sorted(units)) + ")")
    a1.set_xlabel("t (s)")
    a1.legend(fontsize=8, ncol=3)
    for a in (a0, a1):
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def short_run(q_pos: float = 100.0, q_vel: float = 0.1, r_motor: float = 1e-3, r_wheel: float = 1e-1,
              Ts: float = 0.01, horizon_time: float = 0.2, duration: float = 3.0,
              model: VSAModel | None = None) -> tuple[SimResult, dict]:
    """One SLMPC closed loop on the first ``duration`` s of the paper's reference, and its measures.

    ``Q = (q_pos, q_vel)`` on (psi1, dpsi1), ``R = (r_motor, r_motor, r_wheel)`` on the increments,
    the horizon ``round(horizon_time / Ts)`` samples; ``model`` (default the paper's robot) is both
    the controller's and the plant. Returns the run and :func:`vsa.lab.metrics.summarize` of it.
    """
    model = model or VSAModel()
    ctrl = SLMPC(model, Ts=Ts, horizon=int(round(horizon_time / Ts)), Q=(q_pos, q_vel),
                 R=(r_motor, r_motor, r_wheel))
    res = simulate(ctrl, model, paper_reference(Ts=Ts, duration=duration))
    return res, summarize(res, model)


def tuning_panel(duration: float = 3.0) -> Any:
    """An ``ipywidgets.VBox``: sliders (Q, R, Ts, horizon in s) above :func:`fig_tuning` of :func:`short_run`.

    Every change of a slider reruns the ``duration`` s closed loop and redraws; display it in a notebook.
    """
    import ipywidgets as w
    from IPython.display import display

    model = VSAModel()
    log = dict(continuous_update=False, readout_format=".1e")
    controls = {
        "q_pos": w.FloatLogSlider(value=100.0, base=10, min=0, max=4, description="Q ψ", **log),
        "q_vel": w.FloatLogSlider(value=0.1, base=10, min=-3, max=1, description="Q ψ̇", **log),
        "r_motor": w.FloatLogSlider(value=1e-3, base=10, min=-5, max=0, description="R I1,I2", **log),
        "r_wheel": w.FloatLogSlider(value=1e-1, base=10, min=-4, max=1, description="R Iw", **log),
        "Ts": w.SelectionSlider(options=[0.002, 0.005, 0.01, 0.02], value=0.01, description="Ts (s)",
                                continuous_update=False),
        "horizon_time": w.SelectionSlider(options=[0.05, 0.1, 0.2, 0.3, 0.5], value=0.2,
                                          description="horizon (s)", continuous_update=False),
    }
    out = w.Output()

    def redraw(**kw: float) -> None:
        res, s = short_run(duration=duration, model=model, **kw)
        with out:
            out.clear_output(wait=True)
            fig = fig_tuning(res, model, title=f"RMSE {rmse_deg(res):.3f}°, median step "
                                               f"{s['time_ms']['median']:.2f} ms")
            display(fig)
            plt.close(fig)

    sliders = list(controls.values())
    ui = w.VBox([w.HBox([w.VBox(sliders[:3]), w.VBox(sliders[3:])]), out])
    w.interactive_output(redraw, controls)      # draws once now, then on every change
    return ui
