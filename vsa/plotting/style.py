"""Shared styling of the book's figures: controller styles, bounds, labels from the model's metadata, saving.

Book chapter: ``book/08_reproduction.ipynb`` (:func:`save_figure` writes the figures of ``make figures``);
every chapter draws with these helpers.

Labels and units come from the model's metadata (``state_labels``, ``state_units``, ``input_*``,
``output_*``); angles that are outputs are drawn in degrees, all else in the model's own units.
"""
from __future__ import annotations

import os
import re
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import matplotlib.pyplot as plt
import numpy as np

from ..core.model import VSAModel

#: Line style of each named controller in every figure that overlays runs.
CONTROLLER_STYLES: dict[str, dict] = {"SLMPC": dict(color="C0", lw=1.2),
                                      "NMPC (IPOPT)": dict(color="C3", lw=1.0),
                                      "NMPC (RTI)": dict(color="C2", lw=1.0, ls="--")}
#: Bounds and limits (constraint bounds, real-time limits): thin dotted black lines.
BOUND_STYLE: dict = dict(color="k", lw=0.8, ls=":")
#: The reference a run tracks: a thick light grey line under the runs.
REFERENCE_STYLE: dict = dict(color="0.5", lw=2.0, alpha=0.6)

_GREEK = frozenset("alpha beta gamma delta epsilon zeta eta theta iota kappa lambda mu nu xi pi rho "
                   "sigma tau upsilon phi chi psi omega".split())


def controller_style(name: str, i: int) -> dict:
    """Line keywords of run ``name``, the ``i``-th overlaid: :data:`CONTROLLER_STYLES`, else colour C{i+4}.

    >>> controller_style("mine", 1)
    {'color': 'C5', 'lw': 1.0}
    """
    return dict(CONTROLLER_STYLES.get(name, dict(color=f"C{i + 4}", lw=1.0)))


def draw_bounds(ax: Any, lower: float, upper: float, scale: float = 1.0) -> None:
    """The finite ones of two bounds as dotted horizontal lines, times ``scale``."""
    for b in (lower, upper):
        if np.isfinite(b):
            ax.axhline(b * scale, **BOUND_STYLE)


def label_time_grid(axes: np.ndarray, n: int) -> None:
    """Finish a grid (nrows, ncols) filled row by row with ``n`` panels: hide the rest, ``t (s)`` below."""
    ax = axes.ravel()
    for a in ax[n:]:
        a.set_visible(False)
    for a in axes[-1]:
        a.set_xlabel("t (s)")
    if n > 1 and n % 2 == 1 and axes.shape[1] == 2:
        ax[n - 2].tick_params(labelbottom=True)
        ax[n - 2].set_xlabel("t (s)")


class Series(NamedTuple):
    """How a quantity is drawn: its column ``index``, mathtext ``symbol``, drawn ``unit``, ``scale`` to it."""

    index: int
    symbol: str
    unit: str
    scale: float = 1.0

    def convert(self, v: np.ndarray) -> np.ndarray:
        """Values in the model's unit to the drawn unit."""
        return np.asarray(v, dtype=float) * self.scale

    @property
    def label(self) -> str:
        """Axis label ``symbol (unit)``."""
        return self.labelled("")

    def labelled(self, what: str) -> str:
        """Axis label of a derived quantity, ``symbol what (unit)`` (e.g. ``what="error"``)."""
        head = f"{self.symbol} {what}" if what else self.symbol
        return f"{head} ({self.unit})" if self.unit else head

    @property
    def error_label(self) -> str:
        """Axis label of the tracking error, ``$psi_1 - psi_{1,ref}$ (deg)``."""
        return f"${self.symbol[1:-1]} - {reference_symbol(self.symbol)[1:-1]}$ ({self.unit})"


def _series(index: int, symbol: str, unit: str, degrees: bool) -> Series:
    if degrees and unit == "rad":
        return Series(index, symbol, "deg", 180.0 / np.pi)
    return Series(index, symbol, unit)


def metadata(model: Any) -> Any:
    """``model``, or the class of the paper's robot (its metadata) when ``None``."""
    return VSAModel if model is None else model


def state_series(model: Any, name: str, degrees: bool = True) -> Series:
    """State ``name``: its column of ``x``; an angle that is also an output in degrees if ``degrees``."""
    j = model.state_index(name)
    return _series(j, model.state_labels[j], model.state_units[j], degrees and name in model.output_names)


def input_series(model: Any, name: str) -> Series:
    """Input ``name``: its column of ``u``."""
    j = model.input_index(name)
    return _series(j, model.input_labels[j], model.input_units[j], False)


def output_series(model: Any, k: int, degrees: bool = True) -> Series:
    """Output ``k``: column ``k`` of ``y`` and of the reference ``r``; an angle in degrees if ``degrees``."""
    return _series(k, model.output_labels[k], model.output_units[k], degrees)


def expression_names(model: Any) -> tuple[str, ...]:
    """Names of the model's affine constraint expressions (VSA: the compressions ``delta1, delta2``)."""
    return tuple(n for n, _ in model.symbols.get("constraints", ()))


def expression_series(model: Any, name: str) -> Series:
    """Constraint expression ``name`` (m): its column of ``model.constraint_expressions(x)``, in mm."""
    return Series(expression_names(model).index(name), mathtext_symbol(name), "mm", 1e3)


def quantity_series(model: Any, name: str) -> tuple[Series, str]:
    """A named state, constraint expression or input, and where its values are (``"x"``, ``"e"``, ``"u"``)."""
    if name in model.state_names:
        return state_series(model, name), "x"
    if name in model.input_names:
        return input_series(model, name), "u"
    return expression_series(model, name), "e"


def quantity_values(model: Any, run: Any, where: str) -> np.ndarray:
    """The trajectory ``run.x``, ``.u``, ``.y`` or the expressions (``where = "e"``), shape (N, n)."""
    return model.constraint_expressions(run.x) if where == "e" else np.asarray(getattr(run, where))


def quantity_bounds(model: Any, name: str) -> tuple[float, float] | None:
    """Bounds ``(lower, upper)`` of a state, expression or input in the model's units; ``None`` if free."""
    rows = model.state_constraints
    if name in rows.names:
        i = rows.names.index(name)
        return float(rows.lower[i]), float(rows.upper[i])
    if name in model.input_names:
        j = model.input_index(name)
        return float(model.u_lower[j]), float(model.u_upper[j])
    return None


def reference_symbol(symbol: str) -> str:
    """The reference's symbol of an output symbol, ``ref`` added to the subscript.

    >>> print(reference_symbol(r"$\\dot\\psi_1$"), reference_symbol(r"$x_{10}$"), reference_symbol("$y$"))
    $\\dot\\psi_{1,ref}$ $x_{10,ref}$ $y_{ref}$
    """
    m = re.fullmatch(r"\$(.*)_(?:\{(.+)\}|(\w))\$", symbol)
    if m:
        return f"${m.group(1)}_{{{m.group(2) or m.group(3)},ref}}$"
    if symbol.startswith("$") and symbol.endswith("$"):
        return symbol[:-1] + "_{ref}$"
    return f"{symbol}_ref"


def mathtext_symbol(name: str) -> str:
    """A mathtext symbol from a name: a Greek letter, a ``d`` before it a derivative, digits a subscript.

    >>> print(mathtext_symbol("delta1"), mathtext_symbol("dzeta1"), mathtext_symbol("I1"))
    $\\delta_1$ $\\dot\\zeta_1$ $I_1$
    """
    m = re.fullmatch(r"([A-Za-z]+?)_?(\d*)", name)
    if not m:
        return name
    letters, sub = m.groups()
    if letters in _GREEK:
        body = "\\" + letters
    elif letters.startswith("d") and letters[1:] in _GREEK:
        body = r"\dot" + "\\" + letters[1:]
    else:
        body = letters
    return f"${body}_{sub}$" if sub else f"${body}$"


def trajectory_panels(runs: Mapping[str, Any], model: Any, quantities: Sequence[int | str],
                      styles: Sequence[dict], ncols: int,
                      figsize: tuple[float, float]) -> tuple[plt.Figure, np.ndarray]:
    """Overlay runs on a grid, one panel per quantity, bounds dotted; returns the figure and its axes.

    A quantity is an output number (drawn from ``y``, under it the first run's reference ``r``)
    or the name of a state, constraint expression or input (from ``x`` or ``u``); ``styles[i]``
    are the line keywords of run ``i``.
    """
    fig, axes = plt.subplots(-(-len(quantities) // ncols), ncols, figsize=figsize, sharex=True, squeeze=False)
    ax = axes.ravel()
    first = next(iter(runs.values()))
    for a, q in zip(ax, quantities):
        if isinstance(q, str):
            (s, field), name = quantity_series(model, q), q
        else:
            s, field, name = output_series(model, q), "y", model.output_names[q]
            ref = dict(REFERENCE_STYLE, label="reference") if q == 0 else dict(color="0.5", lw=1.5, alpha=0.5)
            a.plot(first.t, s.convert(np.asarray(first.r)[:, q]), **ref)
        for (label, res), st in zip(runs.items(), styles):
            a.plot(res.t, s.convert(quantity_values(model, res, field)[:, s.index]), label=label, **st)
        b = quantity_bounds(model, name)
        if b is not None:
            draw_bounds(a, *b, s.scale)
        a.set_ylabel(s.label)
        a.grid(alpha=0.3)
    label_time_grid(axes, len(quantities))
    ax[0].legend(loc="best", fontsize=8)
    return fig, ax


# PNG/PDF metadata that differs between runs or versions, removed: the same figure gives the same bytes.
_SAVE_METADATA = {"png": {"Software": None}, "pdf": {"Creator": None, "Producer": None, "CreationDate": None}}


def save_figure(fig: Any, path: str | Path) -> list[Path]:
    """Save ``fig`` as ``path.png`` (150 dpi) and ``path.pdf``: the same bytes for the same figure, atomic.

    Each file is written next to its target (with the user's umask) and renamed over it; on any
    exception, ``KeyboardInterrupt`` included, the temporary file is removed and the target left as
    it was. Missing folders are created; an extension of ``path`` is replaced.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in ("png", "pdf"):
        target = path.with_suffix(f".{ext}")
        tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        fh = open(tmp, "xb")
        try:
            with fh:
                fig.savefig(fh, format=ext, dpi=150, bbox_inches="tight", metadata=_SAVE_METADATA[ext])
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        out.append(target)
    return out
