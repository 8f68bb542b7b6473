"""The multiple-shooting trajectory both NMPCs iterate on: settings, bookkeeping, stage linearization.

Book chapter: ``book/07_nmpc.ipynb``.

Both NMPCs minimise the paper's NMPC cost (R on the *absolute* inputs)::

    J = sum_{i=0}^{n_p-1} (y^{k+i} - r^{k+i})' Q (y^{k+i} - r^{k+i}) + u^{k+i}' R u^{k+i}

subject to ``x^{i+1} = Phi(x^i, u^i, w)`` (:func:`~vsa.core.casadi_model.discrete_dynamics`),
the input bounds and the state rows on ``x^{k+1} ... x^{k+n_p}``. :class:`Shooting` keeps the
shooting states ``X`` (n_p+1, n_x) and inputs ``U`` (n_p, n_u), linearizes ``Phi`` along them
(one CasADi function for all stages) and condenses the Gauss-Newton QP with the package's one
:class:`~vsa.core.qp.QPLayout` (variables the input steps, R on the inputs). Offset-free
tracking as SLMPC: ``disturbance`` ``w`` (n_x,) on the dynamics, ``output_disturbance`` ``d``
(n_y,) on the outputs (the cost tracks ``r - d``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .casadi_model import discrete_dynamics, to_casadi
from .checks import choice, flag, integer, positive, weights
from .controller import Diagnostics, control_arguments, settings_with
from .prediction import StatePrediction, trajectory_prediction
from .qp import DenseQP, QPLayout, row_scale


@dataclass(frozen=True)
class ShootingSettings:
    """Options of both NMPCs; the defaults are the paper's NMPC tuning (Sec. III-C).

    ``Ts`` (s) and ``horizon`` as SLMPC's; ``Q`` (20, 0.01) on (psi1, dpsi1) and ``R`` (1e-3, 1e-3,
    1e-4) on the absolute inputs (A), the paper's ``Q_NMPC``, ``R_NMPC``; ``input_weight``, what R weighs:
    ``"absolute"`` (the inputs, the paper's NMPC cost) or ``"increment"`` (their increments ``u^{k+i} -
    u^{k+i-1}``, SLMPC's cost, for comparing the methods on one cost); ``integrator_substeps`` RK4
    steps per sample in ``Phi``; ``soft_weight`` of the relaxation (None: the rule of
    :func:`vsa.core.qp.relaxation_weights`); ``warm_start``; ``tol``, the largest input step (A)
    at which the RTI's :meth:`~vsa.core.rti.RTI.solve_to_convergence` stops (IPOPT's ``tol``).
    """

    Ts: float = 0.01
    horizon: int = 20
    Q: tuple = (20.0, 0.01)
    R: tuple = (1e-3, 1e-3, 1e-4)
    input_weight: str = "absolute"
    integrator_substeps: int = 2
    soft_weight: float | None = None
    warm_start: bool = True
    tol: float = 1e-8

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "Ts", positive(self.Ts, "Ts", "s"))
        set_(self, "horizon", integer(self.horizon, "horizon", 2))
        set_(self, "Q", weights(self.Q, np.size(self.Q), "Q", strict=False))
        set_(self, "R", weights(self.R, np.size(self.R), "R", strict=True))
        choice(self.input_weight, ("absolute", "increment"), "input_weight")
        set_(self, "integrator_substeps", integer(self.integrator_substeps, "integrator_substeps"))
        if self.soft_weight is not None:
            set_(self, "soft_weight", positive(self.soft_weight, "soft_weight"))
        set_(self, "warm_start", flag(self.warm_start, "warm_start"))
        set_(self, "tol", positive(self.tol, "tol"))


class Shooting:
    """The trajectory and what both NMPCs share; subclasses implement ``_shift`` and ``_iterate``."""

    name = ""
    settings_class: type = ShootingSettings

    def __init__(self, model, settings=None, **overrides) -> None:
        self.settings = s = settings_with(settings, self.settings_class, overrides)
        self.model = model
        self.Ts, self.horizon = s.Ts, s.horizon
        self.n_x, self.n_u, self.n_y = model.n_x, model.n_u, model.n_y
        self.C, self.D = model.C, model.D
        self.u_lower, self.u_upper = model.u_lower, model.u_upper
        self.rows = rows = model.state_constraints
        self.Q, self.R = np.array(weights(s.Q, self.n_y, "Q", False)), np.array(weights(s.R, self.n_u, "R", True))
        self.layout = QPLayout(s.horizon, self.Q, self.R, rows, self.u_lower, self.u_upper,
                               variables="absolute", input_weight=s.input_weight)
        self._row_scale = row_scale(rows.lower, rows.upper)
        self.Phi = discrete_dynamics(to_casadi(model), s.Ts, s.integrator_substeps)
        self._lin_eval = None
        self.reset()

    def reset(self) -> None:
        """Forget the trajectory, the disturbance estimates and the diagnostics."""
        self._X: np.ndarray | None = None      # shooting states x^k ... x^{k+n_p}
        self._U: np.ndarray | None = None      # inputs u^k ... u^{k+n_p-1}
        self._u_prev: np.ndarray | None = None  # u^{k-1}, for R on the increments
        self.disturbance: np.ndarray | None = None
        self.output_disturbance: np.ndarray | None = None
        self.diagnostics = Diagnostics()

    @property
    def _w(self) -> np.ndarray:
        return np.zeros(self.n_x) if self.disturbance is None else self.disturbance

    def _tracked(self, r: np.ndarray) -> np.ndarray:
        """The reference ``C x + D u`` tracks: ``r - output_disturbance``."""
        return r if self.output_disturbance is None else r - self.output_disturbance

    @property
    def plan(self) -> np.ndarray | None:
        """The inputs of the last call (horizon, n_u), or None."""
        return None if self._U is None else np.clip(self._U, self.u_lower, self.u_upper)

    @property
    def trajectory(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last shooting trajectory ``(X (horizon+1, n_x), U (horizon, n_u))``, or None."""
        return None if self._X is None else (self._X.copy(), self._U.copy())

    def _initial_guess(self, x: np.ndarray, u_prev: np.ndarray) -> None:
        """Hold ``u_prev`` (clipped) over the horizon and simulate ``Phi`` forward."""
        U = np.tile(np.clip(u_prev, self.u_lower, self.u_upper), (self.horizon, 1))
        X = np.empty((self.horizon + 1, self.n_x))
        X[0] = x
        w = self._w
        for i in range(self.horizon):
            X[i + 1] = np.asarray(self.Phi(X[i], U[i], w)).ravel()
        self._X, self._U = (X if np.all(np.isfinite(X)) else np.tile(x, (self.horizon + 1, 1))), U

    def cost(self, X: np.ndarray, U: np.ndarray, r: np.ndarray) -> float:
        """The NMPC cost ``J`` of a trajectory (no factor ½; the QP's objective is ½ its change)."""
        e = X[:-1] @ self.C.T + U @ self.D.T - self._tracked(r)
        dU = U if self.settings.input_weight == "absolute" else U - np.vstack([self._u_prev, U[:-1]])
        return float((e * e * self.Q).sum() + (dU * dU * self.R).sum())

    def _x_violation(self, x: np.ndarray) -> float:
        return float(np.max(self.rows.violation(x) * self._row_scale, initial=0.0))

    # --- stage linearization and condensing ------------------------------------------
    def linearizer(self) -> ca.Function:
        """``(Z, w) -> (lin, Psi)``: every stage's ``[Phi; vec(A_i'); vec(B_i')]`` and ``Psi_i = A_{i-1}...A_0``.

        ``Z`` (n_x+n_u, horizon) holds the columns ``[xbar^i; ubar^i]``. CasADi is column-major, so
        C-ordered arrays of shapes (horizon, n_x+n_u), (horizon, len) and (horizon+1, n_x, n_x) are
        the memory of ``Z``, ``lin`` and the stack of ``Psi_i``; both horizon loops are loops of one
        stage function (``map``, ``mapaccum``), so the code is the size of one stage.
        """
        N, nx, nu = self.horizon, self.n_x, self.n_u
        x, u, w = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("w", nx)
        xn = self.Phi(x, u, w)
        stage = ca.Function("vsa_rti_stage", [ca.vertcat(x, u), w],
                            [ca.densify(ca.vertcat(xn, ca.vec(ca.jacobian(xn, x).T), ca.vec(ca.jacobian(xn, u).T)))])
        P, col = ca.SX.sym("P", nx, nx), ca.SX.sym("lin", stage.size1_out(0))
        product = ca.Function("vsa_rti_psi_step", [P, col], [ca.mtimes(P, ca.reshape(col[nx:nx + nx * nx], nx, nx))])
        Z, W = ca.MX.sym("Z", nx + nu, N), ca.MX.sym("w", nx)
        lin = stage.map("vsa_rti_stages", "serial", N, [1], [])(Z, W)
        Psi = ca.horzcat(ca.DM.eye(nx), product.mapaccum("vsa_rti_psi", N, {"base": min(N, 21)})(ca.DM.eye(nx), lin))
        return ca.Function("vsa_rti_linearize", [Z, W], [ca.densify(lin), ca.densify(Psi)], ["Z", "w"],
                           ["lin", "Psi"])

    def _bind(self, fun: ca.Function) -> None:
        """Preallocated arrays bound to ``fun`` once: a call is then ``self._lin_eval()``, no conversions."""
        N, nx, nu = self.horizon, self.n_x, self.n_u
        self._lin_Z, self._lin_w = np.zeros((N, nx + nu)), np.zeros(nx)
        self._lin_out, self._lin_psi = np.zeros((N, nx + nx * nx + nx * nu)), np.zeros((N + 1, nx, nx))
        self._lin_buf, self._lin_eval = fun.buffer()
        for i, a in enumerate((self._lin_Z, self._lin_w)):
            self._lin_buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self._lin_out, self._lin_psi)):
            self._lin_buf.set_res(i, memoryview(a))
        o = self._lin_out
        self._lin_views = (o[:, nx:nx + nx * nx].reshape(N, nx, nx), o[:, nx + nx * nx:].reshape(N, nx, nu), o[:, :nx])

    def stage_models(self) -> tuple[np.ndarray, ...]:
        """``A`` (N, n_x, n_x), ``B`` (N, n_x, n_u), the gaps ``d`` (N, n_x) and ``Psi`` (N+1, n_x, n_x).

        ``A, B, Psi`` are views of the buffers (overwritten by the next call).
        """
        if self._lin_eval is None:
            self._bind(self.linearizer())
        nx = self.n_x
        self._lin_Z[:, :nx] = self._X[:-1]
        self._lin_Z[:, nx:] = self._U
        self._lin_w[:] = self._w
        self._lin_eval()
        A, B, xn = self._lin_views
        return A, B, xn - self._X[1:], self._lin_psi

    def linearize(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Jacobians ``A_i = dPhi/dx``, ``B_i = dPhi/du`` and gaps ``d_i = Phi(xbar^i, ubar^i, w) - xbar^{i+1}``."""
        A, B, d, _ = self.stage_models()
        return A.copy(), B.copy(), d

    def condense(self, A: np.ndarray, B: np.ndarray, d: np.ndarray, x: np.ndarray,
                 r: np.ndarray) -> tuple[DenseQP, np.ndarray, np.ndarray]:
        """The Gauss-Newton QP in the input steps: :func:`trajectory_prediction`, then :meth:`QPLayout.condense`.

        Returns the QP, ``Gamma`` (horizon+1, n_x, horizon n_u) and ``xi`` (horizon+1, n_x): the state
        deviations are ``xi + Gamma du`` from ``dx^0 = x - xbar^0``.
        """
        dev = trajectory_prediction(A, B, d, x - self._X[0])
        pred = StatePrediction(x_free=self._X + dev.x_free, Gamma=dev.Gamma)
        qp = self.layout.condense(pred, self._U, self._tracked(r), self.C, self.D, self._u_prev)
        return qp, dev.Gamma, dev.x_free

    # --- one call ---------------------------------------------------------------------
    def control(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray, iterations: int = 1) -> np.ndarray:
        """One NMPC step: the input ``u^k`` (n_u,), finite and inside the input bounds.

        ``u_prev`` seeds the first initial guess only (the cost weighs the inputs, not their
        increments); ``iterations``: SQP steps of the RTI at this sample (IPOPT converges anyway).
        """
        t0 = time.perf_counter()
        x, u_prev, r = control_arguments(self.model, self.horizon, x, u_prev, r)
        self._u_prev = u_prev
        if self._X is None:
            self._initial_guess(x, u_prev)
        else:
            self._shift()
        t1 = time.perf_counter()
        diag = self._iterate(x, r, integer(iterations, "iterations"))
        diag.times = {"shift": t1 - t0, **diag.times, "total": time.perf_counter() - t0}
        diag.x_violation = self._x_violation(x)
        self.diagnostics = diag
        u = np.clip(self._U[0], self.u_lower, self.u_upper)
        return u if np.all(np.isfinite(u)) else np.clip(u_prev, self.u_lower, self.u_upper)
