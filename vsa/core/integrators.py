"""Fixed-step RK4 of ``xdot = f(x, u)`` with the input held: the simulated plant's and the NMPC's scheme.

Book chapter: ``book/06_closed_loop.ipynb`` (the plant) and ``book/07_nmpc.ipynb`` (the NMPC
predicts with the same function on CasADi symbols, so its nominal prediction is the plant's).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any


def rk4_step(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, substeps: int = 1) -> Any:
    """``x`` after ``h`` seconds of ``xdot = f(x, u)``, ``u`` held, by ``substeps`` classical RK4 steps.

    Works on numpy arrays and on CasADi symbols alike.

    Examples
    --------
    >>> import numpy as np
    >>> x = rk4_step(lambda x, u: -x, np.array([1.0]), None, 1.0, substeps=20)
    >>> bool(abs(float(x[0]) - np.exp(-1.0)) < 1e-6)
    True
    """
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * dt * k1, u)
        k3 = f(x + 0.5 * dt * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
