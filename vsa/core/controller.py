"""What every controller here shares: the protocol, the statuses, the diagnostics, the settings rule.

Book chapter: ``book/06_closed_loop.ipynb``.

A controller is anything with ``control(x, u_prev, r) -> u``, ``reset()``, ``Ts``, ``horizon``,
``name`` and ``diagnostics`` (:class:`Controller`); :func:`vsa.lab.simulate.simulate` drives one
and records its :class:`Diagnostics` at every sample. Each controller takes a frozen settings
dataclass whose defaults are the paper's tuning, and keyword overrides of its fields
(:func:`settings_with`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .checks import array

#: The controller statuses, one meaning for every controller.
STATUSES = {
    "optimal": "the hard problem (every constraint as given) was solved",
    "relaxed": ("the hard problem was infeasible or its solver failed (after a cold retry of a warm-started "
                "solve); the state rows were softened with one exact-penalty slack per constrained quantity "
                "over the horizon (vsa.core.qp.soften) and that problem was solved; no state bound is broken "
                "by more than VIOLATION_TOL of its range"),
    "violating": "relaxed, and the plan breaks a state bound by more than VIOLATION_TOL of its range",
    "fallback": "no solution: the previous plan shifted by one sample, clipped to the input bounds",
    "none": "not called yet",
}

#: Slack (violation of a state row in units of its range) above which a relaxed plan is
#: ``"violating"``: 1 %, two orders above the closed loops' linearization error.
VIOLATION_TOL = 1e-2


def relaxed_status(status: str, slack: float) -> str:
    """``"violating"`` for a relaxed plan whose slack exceeds :data:`VIOLATION_TOL`, else ``status``.

    Examples
    --------
    >>> relaxed_status("relaxed", 0.5), relaxed_status("relaxed", 1e-6)
    ('violating', 'relaxed')
    """
    return "violating" if status == "relaxed" and slack > VIOLATION_TOL else status


@dataclass
class Diagnostics:
    """What happened in a controller's last ``control`` call.

    ``status`` (:data:`STATUSES`); ``qp_status``, the solver's own status; ``iterations`` of all
    solves; ``times``, seconds per stage and ``"total"``; ``slack``, the largest relaxation slack;
    ``x_violation``, the measured state's largest violation of a state row (units of its range);
    ``objective`` of the returned plan; ``sqp_iterations`` (RTI).
    """

    status: str = "none"
    qp_status: str = ""
    iterations: int = 0
    times: dict = field(default_factory=dict)
    slack: float = 0.0
    x_violation: float = 0.0
    objective: float = float("nan")
    sqp_iterations: int = 0


@runtime_checkable
class Controller(Protocol):
    """The protocol of every controller (SLMPC, RTI, NMPC, yours): a class follows it by having these.

    ``control(x (n_x,), u_prev (n_u,), r (horizon, n_y)) -> u (n_u,)``: the input to hold over the
    next sample, from the measured state, the input of the previous sample and the output
    reference ``r^k ... r^{k+n_p-1}``; ``reset()`` forgets warm starts and plans.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> from vsa.core.slmpc import SLMPC
    >>> isinstance(SLMPC(VSAModel()), Controller)
    True
    """

    name: str
    Ts: float
    horizon: int
    diagnostics: Diagnostics

    def control(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The input to apply now."""

    def reset(self) -> None:
        """Forget warm starts and previous plans."""


def settings_with(settings, cls: type, overrides: dict):
    """``settings`` (default ``cls()``, the paper's tuning) with the fields in ``overrides`` changed.

    Examples
    --------
    >>> from vsa.core.slmpc import SLMPCSettings
    >>> settings_with(None, SLMPCSettings, {"horizon": 10}).horizon
    10
    """
    settings = cls() if settings is None else settings
    if not isinstance(settings, cls):
        raise ValueError(f"settings must be a {cls.__name__}, got {type(settings).__name__}")
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(map(repr, unknown))} for {cls.__name__}; known: "
                         f"{', '.join(f.name for f in dataclasses.fields(cls))}")
    return dataclasses.replace(settings, **overrides) if overrides else settings


def control_arguments(model, horizon: int, x, u_prev, r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``x``, ``u_prev``, ``r`` of a ``control`` call checked against the model: finite, of the right shapes."""
    return (array(x, (model.n_x,), "x"), array(u_prev, (model.n_u,), "u_prev"),
            array(r, (horizon, model.n_y), "r"))
