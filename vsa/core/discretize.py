"""Exact zero-order-hold discretization of an affine model, eqs. (5)-(11).

Book chapter: ``book/03_discretization.ipynb``.

:func:`discretize` takes one matrix exponential of the augmented matrix
``[[A_c, B_c, K], [0, 0, 0]] Ts``: exact for any ``A_c``, singular included.
:func:`discretize_eq9` is the printed formula (9), which needs ``A_c`` invertible, and
:func:`discretize_euler` the first-order comparison; both are for the book.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg


def discretize(A_c: np.ndarray, B_c: np.ndarray, K: np.ndarray, Ts: float) -> tuple[np.ndarray, ...]:
    """``x[k+1] = A_d x[k] + B_d u[k] + K_d`` (eq. 11) for the input held over ``Ts`` seconds.

    ``A_d = e^{A_c Ts}``, ``B_d = int_0^Ts e^{A_c s} ds B_c`` and ``K_d = int_0^Ts e^{A_c s} ds K``
    are blocks of one exponential, ``expm([[A_c, B_c, K], [0, 0, 0]] Ts) = [[A_d, B_d, K_d], [0, I, 0], ...]``.

    Returns ``A_d`` (n_x, n_x), ``B_d`` (n_x, n_u), ``K_d`` (n_x,).

    Examples
    --------
    A double integrator (``A_c`` singular):

    >>> A = np.array([[0., 1.], [0., 0.]]); B = np.array([[0.], [1.]])
    >>> A_d, B_d, K_d = discretize(A, B, np.zeros(2), 0.1)
    >>> np.round(B_d.ravel(), 4).tolist()
    [0.005, 0.1]
    """
    n, m = B_c.shape
    M = np.zeros((n + m + 1, n + m + 1))
    M[:n, :n] = A_c
    M[:n, n:n + m] = B_c
    M[:n, n + m] = K
    E = scipy.linalg.expm(M * Ts)
    return E[:n, :n], E[:n, n:n + m], E[:n, n + m]


def discretize_eq9(A_c: np.ndarray, B_c: np.ndarray, K: np.ndarray, Ts: float) -> tuple[np.ndarray, ...]:
    """The paper's eq. (9): ``A_d = e^{A_c Ts}``, ``B_d = A_c^{-1}(A_d - I) B_c``, ``K_d = A_c^{-1}(A_d - I) K``.

    ``ValueError`` when ``A_c`` is singular (condition number above 1e12), where eq. (9) does not apply.

    Examples
    --------
    >>> A_d, B_d, K_d = discretize_eq9(np.array([[-1.0]]), np.array([[1.0]]), np.zeros(1), 0.5)
    >>> bool(round(float(B_d[0, 0]), 6) == round(1 - np.exp(-0.5), 6))
    True
    """
    if np.linalg.cond(A_c) > 1e12:
        raise ValueError("A_c is singular: eq. (9) needs A_c invertible; use discretize()")
    A_d = scipy.linalg.expm(A_c * Ts)
    Phi = np.linalg.solve(A_c, A_d - np.eye(A_c.shape[0]))
    return A_d, Phi @ B_c, Phi @ K


def discretize_euler(A_c: np.ndarray, B_c: np.ndarray, K: np.ndarray, Ts: float) -> tuple[np.ndarray, ...]:
    """Forward Euler, ``A_d = I + A_c Ts``, ``B_d = B_c Ts``, ``K_d = K Ts``: first order; can make a stable
    ``A_c`` unstable (a real eigenvalue ``lambda < 0`` once ``Ts > 2 / |lambda|``).

    Examples
    --------
    >>> float(discretize_euler(np.array([[-1.0]]), np.array([[1.0]]), np.zeros(1), 0.1)[0][0, 0])
    0.9
    """
    return np.eye(A_c.shape[0]) + A_c * Ts, B_c * Ts, K * Ts
