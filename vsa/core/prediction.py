"""Prediction of a discrete affine model over the horizon, eqs. (12)-(14), (18), (20)-(21).

Book chapter: ``book/04_prediction_qp.ipynb``.

Two forms of one prediction. The textbook one, :func:`prediction_matrices`, writes the block
matrices of eqs. (13) and (20). The one the controllers run, :class:`StatePrediction`, writes
the predicted states as ``x^{k+i} = x_free[i] + Gamma[i] z`` in the QP's variables ``z``:
:func:`increment_prediction` for SLMPC (one model, ``z`` = the increments δu, eq. 18) and
:func:`trajectory_prediction` for the real-time iteration (one model per stage). The tests
check both against each other and against the explicit :func:`rollout`.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prediction:
    """``ytilde = P x^k + H utilde + E K_d`` (eq. 13) and ``xtilde = P_x x^k + H_x utilde + E_x K_d`` (eq. 20).

    ``ytilde`` stacks ``y^k ... y^{k+n_p-1}``, ``xtilde`` the states ``x^k ... x^{k+n_p}``, and
    ``utilde`` the inputs ``u^k ... u^{k+n_p-1}``. Rows of ``P``: ``C_d A_d^i`` (the printed second
    row ``C_d A_d^2`` is a typo for ``C_d A_d``); block (i, j) of ``H``: ``C_d A_d^{i-1-j} B_d``
    below the diagonal, ``D_d`` on it; rows of ``E``: ``C_d (I + ... + A_d^{i-1})``, row 0 zero.
    """

    P: np.ndarray
    H: np.ndarray
    E: np.ndarray
    P_x: np.ndarray
    H_x: np.ndarray
    E_x: np.ndarray

    @property
    def n_p(self) -> int:
        """Horizon length."""
        return self.H_x.shape[0] // self.P_x.shape[1] - 1


def prediction_matrices(A_d: np.ndarray, B_d: np.ndarray, C_d: np.ndarray, D_d: np.ndarray,
                        n_p: int) -> Prediction:
    """P, H, E (eq. 13) and P_x, H_x, E_x (eq. 20) for a horizon of ``n_p`` steps.

    Examples
    --------
    >>> A = np.array([[1.0, 0.1], [0.0, 1.0]]); B = np.array([[0.0], [0.1]])
    >>> prediction_matrices(A, B, np.eye(2)[:1], np.zeros((1, 1)), 3).H.round(3).tolist()
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]
    """
    n_x, n_u = B_d.shape
    n_y = C_d.shape[0]
    Apow = np.empty((n_p + 1, n_x, n_x))                 # A^0 ... A^{n_p}
    Apow[0] = np.eye(n_x)
    for i in range(n_p):
        Apow[i + 1] = A_d @ Apow[i]
    S = np.zeros((n_p + 1, n_x, n_x))                    # S_i = I + ... + A^{i-1}
    np.cumsum(Apow[:-1], axis=0, out=S[1:])
    AB = np.zeros((n_p + 1, n_x, n_u))                   # 0, B, A B, A^2 B, ...
    AB[1:] = Apow[:-1] @ B_d
    i, j = np.arange(n_p + 1)[:, None], np.arange(n_p)[None, :]
    H_x = AB[np.clip(i - j, 0, None)].transpose(0, 2, 1, 3).reshape((n_p + 1) * n_x, n_p * n_u)
    CB = np.zeros((n_p + 2, n_y, n_u))                   # 0, D, C B, C A B, ...
    CB[1] = D_d
    CB[2:] = C_d @ AB[1:]
    d = np.arange(n_p)[:, None] - np.arange(n_p)[None, :]
    H = CB[np.where(d >= 0, d + 1, 0)].transpose(0, 2, 1, 3).reshape(n_p * n_y, n_p * n_u)
    return Prediction(P=(C_d @ Apow[:n_p]).reshape(n_p * n_y, n_x), H=H,
                      E=(C_d @ S[:n_p]).reshape(n_p * n_y, n_x), P_x=Apow.reshape(-1, n_x), H_x=H_x,
                      E_x=S.reshape(-1, n_x))


def delta_matrix(n_p: int, n_u: int) -> np.ndarray:
    """Δ of Sec. II-C, block lower triangular of identities: ``utilde = ubar + Δ δu``, shape (n_p n_u, n_p n_u).

    Examples
    --------
    >>> delta_matrix(2, 1).tolist()
    [[1.0, 0.0], [1.0, 1.0]]
    """
    return np.kron(np.tril(np.ones((n_p, n_p))), np.eye(n_u))


def rollout(A_d: np.ndarray, B_d: np.ndarray, K_d: np.ndarray, x0: np.ndarray, u_seq: np.ndarray) -> np.ndarray:
    """``x^{i+1} = A_d x^i + B_d u^i + K_d`` one step at a time from ``x0`` for inputs (N, n_u): states (N+1, n_x).

    Examples
    --------
    >>> rollout(np.eye(1), np.eye(1), np.zeros(1), np.zeros(1), np.ones((2, 1))).ravel().tolist()
    [0.0, 1.0, 2.0]
    """
    out = [np.asarray(x0, dtype=float)]
    for u in np.asarray(u_seq, dtype=float):
        out.append(A_d @ out[-1] + B_d @ u + K_d)
    return np.array(out)


class StatePrediction:
    """Predicted states affine in the QP variables: ``x^{k+i} = x_free[i] + Gamma[i] @ z``, i = 0 ... n_p.

    Give ``Gamma`` (n_p+1, n_x, n_z), or ``steps``: the step responses ``S_0 = 0, S_1 ... S_{n_p}``
    (n_p+1, n_x, n_u) of a time-invariant model in the increments, block (i, j) of ``Gamma`` being
    ``S_{max(i-j, 0)}``; then :meth:`sensitivity` gathers from ``M S`` and ``Gamma`` is formed only
    when asked for.

    Examples
    --------
    >>> p = increment_prediction(np.eye(1), np.eye(1), np.zeros(1), np.zeros(1), np.zeros(1), 2)
    >>> p.Gamma[:, 0, :].tolist()
    [[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]
    """

    def __init__(self, x_free: np.ndarray, Gamma: np.ndarray | None = None,
                 steps: np.ndarray | None = None) -> None:
        self.x_free, self._Gamma, self.steps = x_free, Gamma, steps

    @property
    def n_p(self) -> int:
        """Horizon length."""
        return self.x_free.shape[0] - 1

    @property
    def Gamma(self) -> np.ndarray:
        """Sensitivity of the states to ``z``, shape (n_p+1, n_x, n_z)."""
        if self._Gamma is None:
            n_p1, n_x, n_u = self.steps.shape
            self._Gamma = np.take(self.steps.reshape(-1), _step_index(n_p1 - 1, n_x, n_u, 0, n_p1, None))
        return self._Gamma

    def sensitivity(self, M: np.ndarray, start: int, samples: tuple | None = None) -> np.ndarray:
        """``M Gamma[i]`` for ``i = start ... start + n_p - 1``, shape (n_p, m, n_z).

        ``M`` (m, n_x): ``C`` for the outputs (``start = 0``), ``V`` for the constrained quantities
        of ``x^{k+1} ...`` (``start = 1``). ``samples``: keep only the columns of the increments at
        these samples (move blocking).
        """
        n_p = self.n_p
        if self.steps is None:
            G = self._Gamma[start:start + n_p]
            if samples is not None:
                n_u = G.shape[2] // n_p
                G = G[:, :, (np.asarray(samples)[:, None] * n_u + np.arange(n_u)).ravel()]
            return np.matmul(M, G)
        MS = np.matmul(M, self.steps)
        return np.take(MS.reshape(-1), _step_index(n_p, M.shape[0], self.steps.shape[2], start, n_p, samples))

    def states(self, z: np.ndarray) -> np.ndarray:
        """The predicted states ``x^k ... x^{k+n_p}`` for the variables ``z``, shape (n_p+1, n_x)."""
        return self.x_free + self.Gamma @ np.asarray(z, dtype=float)


@functools.lru_cache(maxsize=64)
def _step_index(n_p: int, m: int, n_u: int, start: int, n_rows: int, samples: tuple | None) -> np.ndarray:
    """Gather indices into a (n_p+1, m, n_u) stack: block (i, j) is ``S_{max(i+start-s_j, 0)}``, ``s_j`` the samples."""
    s = np.arange(n_p) if samples is None else np.asarray(samples)
    i = np.arange(n_rows)[:, None, None, None]
    a = np.arange(m)[None, :, None, None]
    j = s[None, None, :, None]
    b = np.arange(n_u)[None, None, None, :]
    idx = np.clip(i + start - j, 0, n_p) * (m * n_u) + a * n_u + b
    return idx.reshape(n_rows, m, s.size * n_u)


def increment_prediction(A_d: np.ndarray, B_d: np.ndarray, K_d: np.ndarray, x: np.ndarray,
                         u_prev: np.ndarray, n_p: int) -> StatePrediction:
    """States over the horizon as affine functions of the increments δu (eqs. 13, 18, 20).

    With ``u^{k+i} = u^{k-1} + δu^k + ... + δu^{k+i}``, ``x^{k+i}`` is the free response with the
    input held at ``u^{k-1}``, ``x_free^i = A_d^i x + sum_{m<i} A_d^m (B_d u^{k-1} + K_d)``, plus
    ``sum_{j<i} S_{i-j} δu^j`` with the step responses ``S_l = sum_{m<l} A_d^m B_d``: one recursion
    forms ``A_d^i [B_d, x, B_d u^{k-1} + K_d]``. It equals ``P_x x + H_x (ubar + Δ δu) + E_x K_d``.

    Examples
    --------
    >>> A = np.array([[1.0, 0.1], [0.0, 1.0]]); B = np.array([[0.0], [0.1]])
    >>> p = increment_prediction(A, B, np.zeros(2), np.zeros(2), np.zeros(1), 2)
    >>> p.states(np.array([1.0, 0.0]))[:, 0].round(3).tolist()
    [0.0, 0.0, 0.01]
    """
    n_x, n_u = B_d.shape
    Z = np.empty((n_p + 1, n_x, n_u + 2))
    Z[0, :, :n_u] = B_d
    Z[0, :, n_u] = x
    Z[0, :, n_u + 1] = B_d @ u_prev + K_d
    for i in range(n_p):
        np.matmul(A_d, Z[i], out=Z[i + 1])
    cum = np.cumsum(Z[:-1], axis=0)                    # sum_{m<=i}, i < n_p
    S = np.zeros((n_p + 1, n_x, n_u))
    S[1:] = cum[:, :, :n_u]
    x_free = Z[:, :, n_u].copy()
    x_free[1:] += cum[:, :, n_u + 1]
    return StatePrediction(x_free=x_free, steps=S)


def trajectory_prediction(A: np.ndarray, B: np.ndarray, d: np.ndarray, dx0: np.ndarray) -> StatePrediction:
    """Deviations along a trajectory with one model per stage (the RTI's prediction).

    ``dx^{i+1} = A_i dx^i + B_i du^i + d_i`` from ``dx0``, with ``A`` (n_p, n_x, n_x), ``B``
    (n_p, n_x, n_u) and the shooting gaps ``d`` (n_p, n_x), gives ``dx^i = xi_i + Gamma_i du``.

    Examples
    --------
    >>> p = trajectory_prediction(np.ones((2, 1, 1)), np.ones((2, 1, 1)), np.zeros((2, 1)), np.zeros(1))
    >>> p.Gamma[:, 0, :].tolist()
    [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
    """
    n_p, n_x, n_u = B.shape
    Gam = np.zeros((n_p + 1, n_x, n_p * n_u))
    xi = np.empty((n_p + 1, n_x))
    xi[0] = dx0
    for i in range(n_p):
        c = i * n_u
        if c:
            np.matmul(A[i], Gam[i, :, :c], out=Gam[i + 1, :, :c])
        Gam[i + 1, :, c:c + n_u] = B[i]
        xi[i + 1] = A[i] @ xi[i] + d[i]
    return StatePrediction(x_free=xi, Gamma=Gam)


def shift_sequence(a: np.ndarray) -> np.ndarray:
    """``a[1], ..., a[n-1], a[n-1]``: a stage-wise sequence one stage on, the last repeated (the next warm start).

    Examples
    --------
    >>> shift_sequence(np.array([[1.0], [2.0], [3.0]])).ravel().tolist()
    [2.0, 3.0, 3.0]
    """
    return np.vstack([a[1:], a[-1:]])
