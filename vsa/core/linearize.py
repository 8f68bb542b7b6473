"""Affine linearization of a nonlinear model at an operating point, eqs. (1)-(4).

Book chapter: ``book/02_linearization.ipynb``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AffineModel:
    """``xdot = A_c x + B_c u + K``, ``y = C_c x + D_c u`` (eq. 4), exact at ``(x_op, u_op)``.

    ``A_c`` (n_x, n_x) and ``B_c`` (n_x, n_u) are the Jacobians of eq. (2), ``K`` (n_x,) the
    constant term ``xdot_op - A_c x_op - B_c u_op`` (the calligraphic K of eq. 4).
    """

    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    D_c: np.ndarray
    K: np.ndarray
    x_op: np.ndarray
    u_op: np.ndarray

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The affine right-hand side ``A_c x + B_c u + K``."""
        return self.A_c @ x + self.B_c @ u + self.K


def linearize(model, x_op: np.ndarray, u_op: np.ndarray) -> AffineModel:
    """Linearize ``xdot = F(x, u)`` at ``(x_op, u_op)``: eqs. (2)-(4), stage 1 of every SLMPC step.

    ``(x_op, u_op)`` need not be an equilibrium: ``K`` takes ``xdot_op = F(x_op, u_op)``.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> lin = linearize(m, x0, u0)
    >>> bool(np.allclose(lin.f(x0, u0), m.f(x0, u0)))
    True
    """
    xdot_op, A_c, B_c = model.linearization(x_op, u_op)
    K = xdot_op - A_c @ x_op - B_c @ u_op
    return AffineModel(A_c=A_c, B_c=B_c, C_c=model.C, D_c=model.D, K=K, x_op=x_op, u_op=u_op)
