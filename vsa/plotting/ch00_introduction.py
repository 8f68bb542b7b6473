"""The paper's Fig. 1 (missing from its text), redrawn from its Sec. II: SLMPC's four stages in the loop.

Book chapter: ``book/00_introduction.ipynb`` (also ``book/06_closed_loop.ipynb``).
"""
from __future__ import annotations

from typing import NamedTuple

import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch


class Stage(NamedTuple):
    """One stage as drawn: title, mathtext lines, the paper's equations, the package's functions doing it
    and the :class:`~vsa.core.slmpc.SLMPC` method calling them."""

    title: str
    what: tuple[str, ...]
    equations: str
    code: tuple[str, ...]
    method: str


#: The four stages of one :meth:`vsa.core.slmpc.SLMPC.control` call, in order.
STAGES: tuple[Stage, ...] = (
    Stage("Linearize",
          (r"$A_c,\ B_c,\ \mathcal{K}$ at the measured",
           r"state $\mathbf{x}^k$ and input $\mathbf{u}^{k-1}$"),
          "eqs. (1)–(4)", ("vsa.core.linearize.linearize",), "linearize_at"),
    Stage("Discretize",
          (r"$A_d,\ B_d,\ \mathbb{K}$: exact for",
           r"an input held over $T_s$"),
          "eqs. (5)–(11)", ("vsa.core.discretize.discretize",), "discretize_model"),
    Stage("Condense",
          (r"prediction $P, H, E$; $P_x, H_x, E_x$",
           r"QP in $\delta\mathbf{u}$: $G_\Delta,\ W_\Delta,\ U$"),
          "eqs. (12)–(22)",
          ("vsa.core.prediction.increment_prediction", "vsa.core.qp.QPLayout.condense"), "condense"),
    Stage("Solve the QP",
          (r"$\delta\mathbf{u}^{*}$; apply its first input",
           r"$\mathbf{u}^k = \mathbf{u}^{k-1} + \delta\mathbf{u}_1$"),
          "eq. (22)", ("vsa.core.qp.solve_daqp", "vsa.core.qp.solve_relaxed"), "control"),
)

#: What simulates the plant in the package (the robot's model, the closed loop).
PLANT_CODE: tuple[str, ...] = ("vsa.core.model.VSAModel", "vsa.lab.simulate.simulate")

_STAGE_FACE = "#e8f0fb"
_STAGE_EDGE = "#2f5d9a"
_PLANT_FACE = "#fbeee3"
_PLANT_EDGE = "#a45a1c"
_MEMORY_FACE = "#eef5e9"
_MEMORY_EDGE = "#4d7a35"
_CODE_COLOR = "#444444"


def _box(ax, x0: float, y0: float, w: float, h: float, face: str, edge: str,
         lines: list[tuple[str, dict]]) -> None:
    ax.add_patch(FancyBboxPatch((x0, y0), w, h, boxstyle="round,pad=0.2,rounding_size=0.8",
                                facecolor=face, edgecolor=edge, linewidth=1.4))
    step = h / (len(lines) + 1)
    for i, (text, style) in enumerate(lines):
        ax.text(x0 + w / 2, y0 + h - step * (i + 1), text, ha="center", va="center", **style)


def _split_name(name: str, width: int = 30) -> list[str]:
    """A dotted name on one line, or on two (split at its last dot) when it is long."""
    if len(name) <= width or "." not in name:
        return [name]
    head, tail = name.rsplit(".", 1)
    return [head + ".", tail]


def _arrow(ax, points: list[tuple[float, float]], color: str = "black") -> None:
    """A polyline with an arrow head at its last point."""
    for (xa, ya), (xb, yb) in zip(points[:-2], points[1:-1]):
        ax.plot([xa, xb], [ya, yb], color=color, linewidth=1.4, solid_capstyle="butt")
    ax.add_patch(FancyArrowPatch(points[-2], points[-1], arrowstyle="-|>", mutation_scale=14,
                                 color=color, linewidth=1.4, shrinkA=0, shrinkB=0))


def fig_scheme(show_code: bool = True, figsize: tuple[float, float] = (10.0, 5.8)) -> plt.Figure:
    """The paper's Fig. 1 redrawn: the four stages in the loop, with the package's functions if ``show_code``.

    Inside the controller frame the stages of :data:`STAGES` run left to right once per sample; the
    first input goes to the plant, the measured state comes back, the input is kept for the next sample.
    """
    fig, ax = plt.subplots(figsize=figsize)
    ax.set_xlim(0, 100)
    ax.set_ylim(0, 56)
    ax.set_axis_off()
    code_style = dict(fontsize=8, family="monospace", color=_CODE_COLOR)

    # The controller frame.
    ax.add_patch(FancyBboxPatch((6, 18), 93.5, 32, boxstyle="round,pad=0.3,rounding_size=1.2",
                                facecolor="none", edgecolor="0.35", linewidth=1.2,
                                linestyle=(0, (5, 3))))
    ax.text(7.5, 48, r"SLMPC, every sample $k$ (every $T_s$)", ha="left", va="center",
            fontsize=11, fontweight="bold", color="0.25")
    if show_code:
        ax.text(98, 48, "vsa.core.slmpc.SLMPC.control(x, u_prev, r)", ha="right", va="center",
                **code_style)

    # The four stages.
    w, h, y0, gap = 20.75, 20.5, 25.8, 2.5
    xs = [7.5 + i * (w + gap) for i in range(len(STAGES))]
    for i, (x0, st) in enumerate(zip(xs, STAGES)):
        lines = [(f"{i + 1}  {st.title}", dict(fontsize=11, fontweight="bold")),
                 *[(t, dict(fontsize=9.5)) for t in st.what],
                 (st.equations, dict(fontsize=9, color="0.35", style="italic"))]
        if show_code:
            lines += [(c, code_style) for name in st.code for c in _split_name(name)]
        _box(ax, x0, y0, w, h, _STAGE_FACE, _STAGE_EDGE, lines)
    mid = y0 + h / 2
    for x0 in xs[1:]:
        _arrow(ax, [(x0 - gap - 0.3, mid), (x0 - 0.3, mid)])

    # Memory of the previous input (inside the controller) under "Condense".
    xm = xs[2]
    _box(ax, xm, 19.5, w, 4.5, _MEMORY_FACE, _MEMORY_EDGE,
         [(r"memory $z^{-1}$: keeps $\mathbf{u}^{k-1}$", dict(fontsize=9.5))])

    # The plant.
    xp, wp = 52.0, 40.0
    plant = [("Plant: the VSA robot", dict(fontsize=11, fontweight="bold")),
             (r"$\dot{\mathbf{x}} = F(\mathbf{x}, \mathbf{u})$, eqs. (23)–(25)", dict(fontsize=9.5))]
    if show_code:
        plant.append((" · ".join(PLANT_CODE), code_style))
    _box(ax, xp, 2.0, wp, 11.0, _PLANT_FACE, _PLANT_EDGE, plant)

    # u^k: from "Solve" down to the plant, with a branch into the memory.
    xu = xs[3] + w / 2
    _arrow(ax, [(xu, y0 - 0.2), (xu, 13.2)], color=_PLANT_EDGE)
    ax.text(xu + 1.0, 16.0, r"$\mathbf{u}^k$, held for $T_s$", ha="left", va="center",
            fontsize=10, color=_PLANT_EDGE)
    _arrow(ax, [(xu, 21.75), (xm + w + 0.3, 21.75)], color=_MEMORY_EDGE)
    # u^{k-1}: into "Condense" (the increments start from it) and "Linearize" (operating point).
    _arrow(ax, [(xm + w / 2, 24.2), (xm + w / 2, y0 - 0.3)], color=_MEMORY_EDGE)
    x1 = xs[0] + w / 2
    _arrow(ax, [(xm - 0.2, 21.75), (x1, 21.75), (x1, y0 - 0.3)], color=_MEMORY_EDGE)
    ax.text((x1 + xm) / 2, 20.3, r"previous input $\mathbf{u}^{k-1}$", ha="center",
            va="center", fontsize=9.5, color=_MEMORY_EDGE)

    # The measured state: from the plant back to "Linearize".
    _arrow(ax, [(xp - 0.3, 7.5), (2.5, 7.5), (2.5, mid), (xs[0] - 0.3, mid)], color="0.15")
    ax.text(28.0, 9.4, r"measured state $\mathbf{x}^k = \mathbf{x}_D^k$ (sensors or an estimator)",
            ha="center", va="center", fontsize=10)

    # The reference, into "Condense".
    xr = xs[2] + w / 2
    _arrow(ax, [(xr, 55.0), (xr, y0 + h + 0.3)], color="0.15")
    ax.text(xr + 1.0, 53.5, r"reference $\vec{\mathbf{r}}_k = [\mathbf{r}^k \dots \mathbf{r}^{k+n_p-1}]$",
            ha="left", va="center", fontsize=10)
    fig.tight_layout(pad=0.2)
    return fig
