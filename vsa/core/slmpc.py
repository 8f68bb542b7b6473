"""Successive-linearization MPC (SLMPC): linearize, discretize, condense, solve -- every sample (Fig. 1).

Book chapter: ``book/06_closed_loop.ipynb`` (``book/05_increments_constraints.ipynb`` for the QP).

One call of :meth:`SLMPC.control` runs the functions the chapters print, in order:
:func:`~vsa.core.linearize.linearize` (eqs. 1-4), :func:`~vsa.core.discretize.discretize`
(5-11), :func:`~vsa.core.prediction.increment_prediction` (12-14, 18, 20),
:meth:`~vsa.core.qp.QPLayout.condense` (15-22), :func:`~vsa.core.qp.solve_daqp` and, when
the hard QP is infeasible, :func:`~vsa.core.qp.solve_relaxed`. Each model stage is a method,
so a subclass may replace one (the compiled stages of :mod:`vsa.fast.compiled`, the tutorial's
defects of :mod:`vsa.lab.tutorial_defects`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .checks import choice, flag, integer, positive, weights
from .controller import Diagnostics, control_arguments, relaxed_status, settings_with
from .discretize import discretize
from .linearize import linearize
from .prediction import increment_prediction, shift_sequence
from .qp import CvxpyQP, DenseQP, QPLayout, active_set, solve_daqp, solve_relaxed


@dataclass(frozen=True)
class SLMPCSettings:
    """The options of :class:`SLMPC`; the defaults are the paper's tuning (Sec. III-B).

    Parameters
    ----------
    Ts : float
        Sampling time (s). Paper: 0.01.
    horizon : int
        ``n_p`` (steps), >= 2 (with ``n_p = 1`` and ``D = 0`` no input reaches the cost). Paper: 20.
    Q : tuple of n_y floats >= 0
        Output weights. Paper: (100, 0.1) on (psi1 rad, dpsi1 rad/s).
    R : tuple of n_u floats > 0
        Input weights. Paper: (1e-3, 1e-3, 1e-1).
    input_weight : {"increment", "absolute"}
        What R weighs: the increments δu (the text's intent, default) or the inputs (the printed
        eq. 19, only a change of variables of eq. 17; chapter 9).
    solver : {"daqp", "cvxpy"}
        DAQP (fast, warm-started) or CVXPY/Clarabel (readable).
    warm_start : bool
        Start DAQP from the previous sample's active set, shifted by one step.
    soft_weight : float or None
        Quadratic weight of the relaxation (:func:`vsa.core.qp.relaxation_weights`).
    blocks : int, tuple of int or None
        Move blocking: ``None`` (every increment free), a number of blocks growing from one sample
        (:func:`growing_blocks`), or block lengths summing to ``horizon``.
    """

    Ts: float = 0.01
    horizon: int = 20
    Q: tuple = (100.0, 0.1)
    R: tuple = (1e-3, 1e-3, 1e-1)
    input_weight: str = "increment"
    solver: str = "daqp"
    warm_start: bool = True
    soft_weight: float | None = None
    blocks: int | tuple | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "Ts", positive(self.Ts, "Ts", "s"))
        set_(self, "horizon", integer(self.horizon, "horizon", 2))
        set_(self, "Q", weights(self.Q, np.size(self.Q), "Q", strict=False))
        set_(self, "R", weights(self.R, np.size(self.R), "R", strict=True))
        choice(self.input_weight, ("increment", "absolute"), "input_weight")
        choice(self.solver, ("daqp", "cvxpy"), "solver")
        flag(self.warm_start, "warm_start")
        if self.soft_weight is not None:
            set_(self, "soft_weight", positive(self.soft_weight, "soft_weight"))
        if isinstance(self.blocks, (int, np.integer)) and not isinstance(self.blocks, bool):
            set_(self, "blocks", tuple(growing_blocks(self.horizon, integer(self.blocks, "blocks"))))
        elif self.blocks is not None:
            b = tuple(integer(v, "blocks[i]") for v in self.blocks)
            if sum(b) != self.horizon:
                raise ValueError(f"blocks must sum to horizon={self.horizon}, got {b}")
            set_(self, "blocks", b)


#: The paper's SLMPC tuning.
PAPER_SLMPC = SLMPCSettings()


def growing_blocks(n_p: int, n_blocks: int) -> list[int]:
    """``n_blocks`` block lengths growing geometrically from 1 and summing to ``n_p``.

    The first moves stay free (the first input is the one applied), the far future is coarse:
    the ratio ``q`` solves ``1 + q + ... + q^(n_blocks-1) = n_p``, the block ends are rounded and
    kept strictly increasing.

    Examples
    --------
    >>> growing_blocks(100, 5)
    [1, 3, 8, 23, 65]
    """
    if not 1 <= n_blocks <= n_p:
        raise ValueError(f"blocks must be in 1..horizon={n_p}, got {n_blocks}")
    if n_blocks in (1, n_p):
        return [n_p] if n_blocks == 1 else [1] * n_p
    lo, hi = 1.0, 2.0
    while np.sum(hi ** np.arange(n_blocks)) < n_p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.sum(mid ** np.arange(n_blocks)) < n_p else (lo, mid)
    ends = np.round(np.cumsum(hi ** np.arange(n_blocks))).astype(int)
    ends[-1] = n_p
    for j in range(1, n_blocks):                 # strictly increasing ...
        ends[j] = max(ends[j], ends[j - 1] + 1)
    for j in range(n_blocks - 2, -1, -1):        # ... with room for the later blocks
        ends[j] = min(ends[j], ends[j + 1] - 1)
    return sorted(np.diff(np.concatenate([[0], ends])).astype(int).tolist())


class SLMPC:
    """Successive-linearization MPC of Sec. II, the paper's controller.

    Every :meth:`control` linearizes the model at the measured state and the previous input
    (eqs. 1-4), discretizes exactly (5-11), condenses the δu-QP (12-22) and solves it; the first
    input of the plan is returned.

    Parameters
    ----------
    model : SymbolicModel
        The prediction model, e.g. :class:`vsa.core.model.VSAModel` (its constraints are the QP's).
    settings : SLMPCSettings, optional
        Default :data:`PAPER_SLMPC`.
    **overrides
        Fields of :class:`SLMPCSettings` to change.

    Attributes
    ----------
    layout : QPLayout
        The QP's variables, rows, scaling and groups.
    disturbance, output_disturbance : ndarray or None
        Estimated ``w`` in ``x' = F(x, u) + w`` (n_x,) and ``d`` in ``y = C x + D u + d`` (n_y,),
        predicted with (offset-free tracking); :func:`vsa.lab.simulate.simulate` sets them from an EKF.
    plan : ndarray, shape (horizon, n_u)
        The inputs of the last solve.
    diagnostics : Diagnostics
        What happened in the last call.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> mpc = SLMPC(m)
    >>> u = mpc.control(x0, u0, np.tile([-np.pi / 2 + 0.1, 0.0], (20, 1)))
    >>> mpc.diagnostics.status, u.shape
    ('optimal', (3,))
    """

    name = "SLMPC"
    backend = "numpy"          # how the step is computed (vsa.fast has the compiled ones)
    fallback_reason = ""     # why an accelerator was not used (vsa.experiment.make_controller)

    def __init__(self, model, settings: SLMPCSettings | None = None, **overrides) -> None:
        self.settings = s = settings_with(settings, SLMPCSettings, overrides)
        self.model = model
        self.Ts, self.horizon = s.Ts, s.horizon
        self.layout = QPLayout(s.horizon, weights(s.Q, model.n_y, "Q", strict=False),
                               weights(s.R, model.n_u, "R", strict=True), model.state_constraints,
                               model.u_lower, model.u_upper, input_weight=s.input_weight, blocks=s.blocks)
        self._cvx = CvxpyQP() if s.solver == "cvxpy" else None
        self.reset()

    def reset(self) -> None:
        """Forget the warm start, the plan and the disturbance estimates."""
        self.disturbance: np.ndarray | None = None
        self.output_disturbance: np.ndarray | None = None
        self._sense: np.ndarray | None = None
        self.plan: np.ndarray | None = None
        self.last_qp: DenseQP | None = None
        self.diagnostics = Diagnostics()

    # --- the three model stages, one method each ---------------------------------------
    def linearize_at(self, x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, ...]:
        """Stage 1: ``A_c, B_c`` (eq. 2) and ``K`` (eq. 4) at ``(x, u_prev)``; ``K`` takes :attr:`disturbance`."""
        lin = linearize(self.model, x, u_prev)
        return lin.A_c, lin.B_c, lin.K if self.disturbance is None else lin.K + self.disturbance

    def discretize_model(self, A_c: np.ndarray, B_c: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, ...]:
        """Stage 2: ``A_d, B_d, K_d`` by the exact zero-order hold (eqs. 5-11)."""
        return discretize(A_c, B_c, K, self.Ts)

    def condense(self, A_d: np.ndarray, B_d: np.ndarray, K_d: np.ndarray, x: np.ndarray, u_prev: np.ndarray,
                 r: np.ndarray) -> DenseQP:
        """Stage 3: the δu-QP of eq. (22); the outputs track ``r - output_disturbance``."""
        m = self.model
        pred = increment_prediction(A_d, B_d, K_d, x, u_prev, self.horizon)
        if self.output_disturbance is not None:
            r = r - self.output_disturbance
        return self.layout.condense(pred, np.broadcast_to(u_prev, (self.horizon, m.n_u)), r, m.C, m.D)

    def build_qp(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray) -> tuple[DenseQP, dict]:
        """Stages 1-3: the QP of this sample and the seconds each stage took."""
        t0 = time.perf_counter()
        A_c, B_c, K = self.linearize_at(x, u_prev)
        t1 = time.perf_counter()
        A_d, B_d, K_d = self.discretize_model(A_c, B_c, K)
        t2 = time.perf_counter()
        qp = self.condense(A_d, B_d, K_d, x, u_prev, r)
        return qp, {"linearize": t1 - t0, "discretize": t2 - t1, "condense": time.perf_counter() - t2}

    # --- one sample -------------------------------------------------------------------
    def control(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray) -> np.ndarray:
        """One SLMPC step: the input ``u^k`` (n_u,), finite and inside the input bounds.

        ``x`` (n_x,) is the measured state, ``u_prev`` (n_u,) the input of the previous sample,
        ``r`` (horizon, n_y) the output reference at ``k ... k+n_p-1``.
        """
        t0 = time.perf_counter()
        m = self.model
        x, u_prev, r = control_arguments(m, self.horizon, x, u_prev, r)
        qp, times = self.build_qp(x, u_prev, r)
        t1 = time.perf_counter()
        if self._cvx is not None:
            first, solve = self._cvx.solve(qp), self._cvx.solve
        else:
            sense = self._sense if self.settings.warm_start else None
            first, solve = solve_daqp(qp, sense), solve_daqp
        res = solve_relaxed(qp, self.layout.groups, first, solve, self.settings.soft_weight)
        self._sense = (self.layout.shift_active_set(active_set(res.lam))
                       if self.settings.warm_start and res.lam is not None else None)
        t2 = time.perf_counter()
        if res.z is None:             # no solution: the previous plan one sample on
            plan = shift_sequence(self.plan) if self.plan is not None else np.tile(u_prev, (self.horizon, 1))
            objective = float("nan")
        else:
            plan = self.layout.inputs(u_prev, res.z)
            objective = res.solution.objective
            if res.status != "optimal" or not np.isfinite(objective):   # (CVXPY reports none)
                objective = qp.objective(res.z)
        self.plan = np.clip(plan, m.u_lower, m.u_upper)
        self.last_qp = qp
        times["solve"] = t2 - t1
        times["total"] = time.perf_counter() - t0
        self.diagnostics = Diagnostics(status=relaxed_status(res.status, res.slack), qp_status=res.solution.status,
                                       iterations=res.iterations, slack=res.slack, objective=objective,
                                       times=times)
        return self.plan[0].copy()
