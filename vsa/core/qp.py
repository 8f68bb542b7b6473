"""The condensed MPC quadratic program, eqs. (15)-(22): its layout, its solvers, its relaxation.

Book chapters: ``book/04_prediction_qp.ipynb`` and ``book/05_increments_constraints.ipynb``.

:class:`QPLayout` turns a :class:`~vsa.core.prediction.StatePrediction` into the dense QP
``min ½ z' H z + f' z  s.t.  lower <= A z <= upper`` (:class:`DenseQP`); the one condensing of
the package, used by SLMPC (``z`` = the increments δu, eq. 22), by move blocking (the increments
of a few samples only) and by the real-time iteration (``z`` = the input steps). Input bounds are
general rows (the printed (22c) is invalid); the state rows act on ``x^{k+1} ... x^{k+n_p}`` (the
rows of ``x^k`` do not depend on ``z``). Every row is divided by its range: DAQP's tolerances
are absolute.

Two solvers give the same answer: :func:`solve_daqp` (DAQP, dual active set, warm-started: the
real-time path) and :class:`CvxpyQP` (CVXPY, readable). When the hard QP is infeasible,
:func:`solve_relaxed` solves the exact-penalty relaxation of :func:`soften`.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import daqp
import numpy as np

from .prediction import StatePrediction, shift_sequence

#: DAQP exit flags (its ``DAQP_EXIT_*`` constants) and the status names used here; a flag not
#: listed is ``"daqp_exitflag_<n>"``, a failure.
DAQP_STATUS = {4: "optimal_inexact", 3: "optimal", 2: "soft_optimal", 1: "optimal", -1: "infeasible",
               -2: "cycling", -3: "unbounded", -4: "iteration_limit", -5: "nonconvex",
               -6: "overdetermined_initial", -7: "time_limit", -8: "unsupported"}

#: CVXPY's statuses and the names used here (``optimal_inaccurate`` is not optimal).
CVXPY_STATUS = {"optimal": "optimal", "optimal_inaccurate": "optimal_inexact", "infeasible": "infeasible",
                "infeasible_inaccurate": "infeasible_inexact", "unbounded": "unbounded",
                "unbounded_inaccurate": "unbounded_inexact", "user_limit": "iteration_limit",
                "infeasible_or_unbounded": "infeasible_or_unbounded", "solver_error": "error"}

OK_STATUSES = frozenset({"optimal", "soft_optimal"})
INEXACT_STATUSES = frozenset({"optimal_inexact"})

#: Relaxation weight per unit of :func:`penalty_scale`.
PENALTY_FACTOR = 1e4

#: Largest memory the dense QP of one sample may take (bytes).
MAX_QP_BYTES = 4 * 2**30


@dataclass
class DenseQP:
    """``min ½ z' H z + f' z  s.t.  lower <= A z <= upper``; ``blocks`` names row ranges (``"input"``, ``"state"``)."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    blocks: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.H.shape[0]

    def objective(self, z: np.ndarray) -> float:
        """``½ z' H z + f' z``."""
        return float(0.5 * z @ self.H @ z + self.f @ z)

    def max_violation(self, z: np.ndarray) -> float:
        """Largest row violation at ``z`` (0 when feasible)."""
        a = self.A @ z
        return float(max(0.0, np.max(self.lower - a, initial=0.0), np.max(a - self.upper, initial=0.0)))


@dataclass
class QPSolution:
    """A solve's minimizer ``z``, solver ``status``, ``iterations``, row multipliers ``lam``
    (positive: upper bound active), whether it was ``warm_started`` and its ``objective``."""

    z: np.ndarray
    status: str
    iterations: int = 0
    lam: np.ndarray | None = None
    warm_started: bool = False
    objective: float = float("nan")

    @property
    def ok(self) -> bool:
        """Whether the solver reported an optimal solution."""
        return self.status in OK_STATUSES

    @property
    def inexact(self) -> bool:
        """Whether the solver reported an optimal but inexact solution."""
        return self.status in INEXACT_STATUSES


def solve_daqp(qp: DenseQP, sense: np.ndarray | None = None, **settings) -> QPSolution:
    """Solve ``qp`` with DAQP; ``sense`` (int32, one per row: 1 upper active, 3 lower, 0 not) warm-starts it.

    ``primal_tol`` defaults to 1e-8 (rows in unit range; DAQP's 1e-6 lets degenerate steps trade
    feasibility for cost).

    Examples
    --------
    >>> qp = DenseQP(np.eye(1), np.array([-2.0]), np.eye(1), np.array([-1.0]), np.array([1.0]))
    >>> sol = solve_daqp(qp); sol.status, float(sol.z[0])
    ('optimal', 1.0)
    """
    m = qp.A.shape[0]
    warm = sense is not None and bool(np.any(sense))
    if sense is None:
        sense = np.zeros(m, dtype=np.intc)
    settings.setdefault("primal_tol", 1e-8)
    x, fval, flag, info = daqp.solve(
        np.ascontiguousarray(qp.H), np.ascontiguousarray(qp.f), np.ascontiguousarray(qp.A),
        np.ascontiguousarray(qp.upper), np.ascontiguousarray(qp.lower),
        np.ascontiguousarray(sense, dtype=np.intc), **settings)
    status = DAQP_STATUS.get(int(flag), f"daqp_exitflag_{int(flag)}")
    z = np.asarray(x, dtype=float)
    if (status in OK_STATUSES or status in INEXACT_STATUSES) and not np.all(np.isfinite(z)):
        status = "error: non-finite solution"
    return QPSolution(z=z, status=status, iterations=int(info.get("iterations", 0)),
                      lam=np.asarray(info.get("lam", np.zeros(m)), dtype=float), warm_started=warm,
                      objective=float(fval))


def active_set(lam: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """DAQP ``sense`` flags from multipliers: 1 upper active, 3 lower active, 0 inactive.

    Examples
    --------
    >>> active_set(np.array([0.5, 0.0, -2.0])).tolist()
    [1, 0, 3]
    """
    s = np.zeros(lam.shape, dtype=np.intc)
    s[lam > tol] = 1
    s[lam < -tol] = 3
    return s


class CvxpyQP:
    """The same QP in CVXPY (default solver Clarabel, tight tolerances), compiled once per size.

    The Hessian enters through its Cholesky factor ``L`` (``H = L'L``): ``sum_squares(L z)`` is
    DPP, ``quad_form`` with a parameter matrix is not.

    Examples
    --------
    >>> qp = DenseQP(np.eye(1), np.array([-2.0]), np.eye(1), np.array([-1.0]), np.array([1.0]))
    >>> sol = CvxpyQP().solve(qp); sol.status, round(float(sol.z[0]), 6)
    ('optimal', 1.0)
    """

    def __init__(self, solver: str = "CLARABEL", **solver_options) -> None:
        import cvxpy as cp

        self.cp, self.solver = cp, solver
        self.options = solver_options or {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}
        self._problems: dict = {}

    def problem(self, n: int, m: int) -> tuple:
        """``(problem, z, L, f, A, lower, upper)``: the problem for ``n`` variables and ``m`` rows, its Parameters."""
        if (n, m) not in self._problems:
            cp = self.cp
            z = cp.Variable(n, name="du")
            L, f = cp.Parameter((n, n), name="L"), cp.Parameter(n, name="W_Delta")
            A, lo, hi = cp.Parameter((m, n), name="U"), cp.Parameter(m, name="U_l"), cp.Parameter(m, name="U_u")
            prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(L @ z) + f @ z), [A @ z <= hi, A @ z >= lo])
            self._problems[n, m] = (prob, z, L, f, A, lo, hi)
        return self._problems[n, m]

    def solve(self, qp: DenseQP) -> QPSolution:
        """Solve ``qp``; a Hessian that is not positive definite or a solver error is a status, not an exception."""
        prob, z, L, f, A, lo, hi = self.problem(qp.n, qp.A.shape[0])
        fail = QPSolution(z=np.zeros(qp.n), status="error")
        try:
            L.value = np.linalg.cholesky(qp.H).T
        except np.linalg.LinAlgError:
            fail.status = "error: Hessian not positive definite"
            return fail
        f.value, A.value = qp.f, qp.A
        lo.value, hi.value = np.maximum(qp.lower, -1e20), np.minimum(qp.upper, 1e20)
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                prob.solve(solver=self.solver, **self.options)
        except (self.cp.error.SolverError, ValueError, ArithmeticError) as exc:
            fail.status = f"error: {exc}"
            return fail
        status = CVXPY_STATUS.get(prob.status, f"cvxpy_{prob.status}")
        zv = np.zeros(qp.n) if z.value is None else np.asarray(z.value, float)
        lam = None
        if status in OK_STATUSES or status in INEXACT_STATUSES:
            lam = np.asarray(prob.constraints[0].dual_value, float) - np.asarray(prob.constraints[1].dual_value,
                                                                                  float)
        iters = prob.solver_stats.num_iters if prob.solver_stats is not None else 0
        return QPSolution(z=zv, status=status, iterations=int(iters or 0), lam=lam)


# --------------------------------------------------------------------------------------
# The relaxation of an infeasible QP
# --------------------------------------------------------------------------------------
def soften(qp: DenseQP, groups: np.ndarray, weight: float, quadratic_weight: float | None = None) -> DenseQP:
    """Exact-penalty slacks on the state rows of ``qp``: one slack ``s_g >= 0`` per group ``g``.

    The slack widens all rows of its group (one constrained quantity over the whole horizon) on
    both sides, ``lower - s_g <= a z <= upper + s_g``, at the cost ``weight s_g + ½ quadratic_weight
    s_g^2`` (default ``quadratic_weight = weight``). The penalty is *exact* -- the relaxed QP has
    the hard solution with ``s = 0`` whenever the hard QP is feasible -- once ``weight`` exceeds,
    for every group, the **sum** of the absolute multipliers of its rows: one slack widens all of
    them at once. Returns the QP in ``[z, s]``.

    Examples
    --------
    Two rows ``z_i <= 1`` in one group, both active with multiplier 2: exact above 2 + 2 = 4.

    >>> qp = DenseQP(np.eye(2), np.array([-3.0, -3.0]), np.eye(2), np.full(2, -10.0), np.ones(2),
    ...              blocks={"state": slice(0, 2)})
    >>> round(float(solve_daqp(soften(qp, np.array([0, 0]), 3.0)).z[2]), 6)
    0.2
    >>> abs(round(float(solve_daqp(soften(qp, np.array([0, 0]), 5.0)).z[2]), 6))
    0.0
    """
    n = qp.n
    n_g = int(groups.max()) + 1 if groups.size else 0
    st = qp.blocks.get("state", slice(0, 0))
    rows = np.arange(qp.A.shape[0])
    hard = np.setdiff1d(rows, rows[st])
    As = qp.A[st]
    Sg = np.zeros((As.shape[0], n_g))
    Sg[np.arange(As.shape[0]), groups] = 1.0
    inf = np.full(As.shape[0], np.inf)
    A = np.block([[qp.A[hard], np.zeros((hard.size, n_g))], [As, -Sg], [As, Sg],
                  [np.zeros((n_g, n)), np.eye(n_g)]])
    lower = np.concatenate([qp.lower[hard], -inf, qp.lower[st], np.zeros(n_g)])
    upper = np.concatenate([qp.upper[hard], qp.upper[st], inf, np.full(n_g, np.inf)])
    H = np.zeros((n + n_g, n + n_g))
    H[:n, :n] = qp.H
    H[n:, n:] = (weight if quadratic_weight is None else quadratic_weight) * np.eye(n_g)
    return DenseQP(H=H, f=np.concatenate([qp.f, np.full(n_g, weight)]), A=A, lower=lower, upper=upper,
                   blocks={"hard": slice(0, hard.size)})


def penalty_scale(qp: DenseQP) -> float:
    """``1 + max|diag H| + ||f||_inf``: the size of the multipliers an exact penalty must beat.

    Examples
    --------
    >>> penalty_scale(DenseQP(2 * np.eye(1), np.array([-5.0]), np.eye(1), np.zeros(1), np.ones(1)))
    8.0
    """
    return 1.0 + float(np.max(np.abs(np.diag(qp.H)), initial=0.0)) + float(np.max(np.abs(qp.f), initial=0.0))


def relaxation_weights(qp: DenseQP, soft_weight: float | None = None) -> tuple[float, float]:
    """``(w, w_q)``, the rule of every controller here: ``w_q = soft_weight`` or ``1e4 (1 + max|diag H|)``,
    ``w = max(w_q, 1e4 penalty_scale(qp))`` -- the penalty stays exact when the linear term is large.

    Examples
    --------
    >>> relaxation_weights(DenseQP(2 * np.eye(1), np.array([-5.0]), np.eye(1), np.zeros(1), np.ones(1)))
    (80000.0, 30000.0)
    """
    w_quad = soft_weight or PENALTY_FACTOR * (1.0 + float(np.max(np.abs(np.diag(qp.H)), initial=0.0)))
    return float(max(w_quad, PENALTY_FACTOR * penalty_scale(qp))), float(w_quad)


@dataclass
class RelaxedResult:
    """The outcome of :func:`solve_relaxed`: ``z`` (None on fallback), ``status`` (``"optimal"``,
    ``"relaxed"``, ``"fallback"``), the largest ``slack``, the ``solution`` returned, all ``iterations``."""

    z: np.ndarray | None
    status: str
    slack: float
    solution: QPSolution
    iterations: int

    @property
    def lam(self) -> np.ndarray | None:
        """The hard QP's multipliers when it was solved (the next warm start), else None."""
        return self.solution.lam if self.status == "optimal" else None


def _accept_inexact(qp: DenseQP, sols: list[QPSolution], tol: float) -> QPSolution | None:
    """The inexact solution with the smallest row violation, if that is at most ``tol``."""
    best, best_v = None, tol
    for s in sols:
        if s.inexact and np.all(np.isfinite(s.z)):
            v = qp.max_violation(s.z)
            if v <= best_v:
                best, best_v = s, v
    return best


def solve_relaxed(qp: DenseQP, groups: np.ndarray, first: QPSolution, solve,
                  soft_weight: float | None = None, inexact_tol: float = 1e-6) -> RelaxedResult:
    """Accept the hard solve ``first``, or retry it cold, or solve the relaxation of :func:`soften`.

    In this order: ``first`` optimal -- ``"optimal"``; failed but warm-started -- solved again cold
    (``solve(qp)``); an inexact solution (DAQP flag 4) breaking no row by more than ``inexact_tol``
    (rows in unit range) -- ``"optimal"``; else the relaxation with the weights of
    :func:`relaxation_weights`, solved -- ``"relaxed"``; else ``"fallback"``.

    Examples
    --------
    >>> qp = DenseQP(np.eye(1), np.array([-2.0]), np.eye(1), np.array([-1.0]), np.array([1.0]),
    ...              blocks={"state": slice(0, 1)})
    >>> res = solve_relaxed(qp, np.array([0]), solve_daqp(qp), solve_daqp)
    >>> res.status, float(res.z[0])
    ('optimal', 1.0)
    """
    if first.ok:
        return RelaxedResult(first.z, "optimal", 0.0, first, first.iterations)
    iters, tried = first.iterations, [first]
    if first.warm_started:
        cold = solve(qp)
        iters += cold.iterations
        if cold.ok:
            return RelaxedResult(cold.z, "optimal", 0.0, cold, iters)
        tried.append(cold)
    good = _accept_inexact(qp, tried, inexact_tol)
    if good is not None:
        return RelaxedResult(good.z, "optimal", 0.0, good, iters)
    weight, w_quad = relaxation_weights(qp, soft_weight)
    soft = soften(qp, groups, weight, w_quad)
    sol = solve(soft)
    iters += sol.iterations
    if sol.ok or _accept_inexact(soft, [sol], inexact_tol) is not None:
        return RelaxedResult(sol.z[:qp.n], "relaxed", float(np.max(sol.z[qp.n:], initial=0.0)), sol, iters)
    return RelaxedResult(None, "fallback", 0.0, sol, iters)


# --------------------------------------------------------------------------------------
# The layout: from a prediction to the QP
# --------------------------------------------------------------------------------------
def row_scale(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``1 / (upper - lower)`` where that range is finite and positive, else 1.

    Examples
    --------
    >>> row_scale(np.array([-1.0, 0.0]), np.array([1.0, np.inf])).tolist()
    [0.5, 1.0]
    """
    rng = upper - lower
    return 1.0 / np.where(np.isfinite(rng) & (rng > 0), rng, 1.0)


class QPLayout:
    """The condensed QP's variables, rows, scaling and constraint groups, shared by every controller.

    The variables ``z`` give the inputs ``U = U0 + T z`` (n_p, n_u): the increments δu
    (``variables="increment"``, ``T = Δ``, ``U0 = u^{k-1}``; SLMPC, eq. 18) or the input steps
    (``"absolute"``, ``T = I``, ``U0`` the stored inputs; the RTI). :meth:`condense` builds

    * the cost ``½ sum_i (y^{k+i} - r^{k+i})' Q (...)`` plus ``½ sum_i δu^{k+i}' R δu^{k+i}``
      (``input_weight="increment"``, R on the increments ``δu^{k+i} = u^{k+i} - u^{k+i-1}``: the
      text's intent; with the input steps as variables it needs ``u^{k-1}``) or ``½ U' R U``
      (``"absolute"``: the printed eq. (19), and the NMPC's cost);
    * the input rows ``u_lower <= U0 + T z <= u_upper`` and the state rows ``lower <= V x^{k+i} + c
      <= upper``, ``i = 1 ... n_p``, each divided by its range;
    * :attr:`groups`, one per constrained quantity over the horizon, for :func:`soften`.

    With ``blocks`` (lengths summing to ``horizon``; increments only) the inputs move only at the
    first sample of each block: ``z`` holds the increments of those samples (move blocking).

    Parameters
    ----------
    horizon : int
        ``n_p`` (steps).
    Q : sequence of n_y floats
        Output-error weights (the diagonal of each block of Q in eq. 15).
    R : sequence of n_u floats
        Input weights.
    rows : StateConstraintRows
        The state constraints ``lower <= V x + c <= upper``.
    u_lower, u_upper : ndarray, shape (n_u,)
        Input bounds.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel()
    >>> lay = QPLayout(20, (100, 0.1), (1e-3, 1e-3, 1e-1), m.state_constraints, m.u_lower, m.u_upper)
    >>> lay.blocks["state"], lay.groups[:7].tolist()
    (slice(60, 160, None), [0, 1, 2, 3, 4, 0, 1])
    """

    def __init__(self, horizon: int, Q, R, rows, u_lower: np.ndarray, u_upper: np.ndarray,
                 variables: str = "increment", input_weight: str = "increment",
                 blocks: tuple[int, ...] | None = None) -> None:
        n_p, n_u, n_y = horizon, len(R), len(Q)
        self.n_x, self.n_u, self.n_y, self.n_p, self.n_c = rows.V.shape[1], n_u, n_y, n_p, rows.n_c
        self.variables, self.input_weight = variables, input_weight
        lengths = np.ones(n_p, int) if blocks is None else np.asarray(blocks, int)
        self.samples = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)   # where z moves the inputs
        self._cols = None if blocks is None else tuple(self.samples.tolist())
        n_z = self.samples.size * n_u
        if 32 * n_z * (n_z + n_p * (n_u + self.n_c)) > MAX_QP_BYTES:
            raise ValueError(f"horizon={horizon}: the dense QP would need more than {MAX_QP_BYTES / 2**30:.0f} GiB;"
                             " use blocks= or a shorter horizon")
        self.q = np.tile(np.asarray(Q, float), n_p)
        self.r = np.tile(np.asarray(R, float), n_p)
        if variables == "increment":
            steps = (np.arange(n_p)[:, None] >= self.samples[None, :]).astype(float)
            self.T = np.kron(steps, np.eye(n_u))
        else:
            self.T = np.eye(n_p * n_u)
        self.rows = rows
        self.u_lower, self.u_upper = np.asarray(u_lower, float), np.asarray(u_upper, float)
        s_scale, self._u_scale = row_scale(rows.lower, rows.upper), row_scale(self.u_lower, self.u_upper)
        self.Vs, self.cs = rows.V * s_scale[:, None], rows.c * s_scale
        self._xs_lo, self._xs_hi = np.tile(rows.lower * s_scale, n_p), np.tile(rows.upper * s_scale, n_p)
        in_rows = (self.samples[:, None] * n_u + np.arange(n_u)).ravel()        # the rows that can bind
        self.A_in = self.T[in_rows] * np.tile(self._u_scale, self.samples.size)[:, None]
        m_in = self.A_in.shape[0]
        self.blocks = {"input": slice(0, m_in), "state": slice(m_in, m_in + n_p * self.n_c)}
        self.groups = np.tile(np.arange(self.n_c), n_p)
        # warm start: an input row takes the flag of the row holding the next sample, the state rows
        # of stage i those of stage i + 1 (the last stage keeps its own)
        block_of = np.repeat(np.arange(self.samples.size), lengths)
        nxt = block_of[np.minimum(self.samples + 1, n_p - 1)]
        st = np.arange(n_p * self.n_c).reshape(n_p, self.n_c) + m_in
        self._shift = np.concatenate([(nxt[:, None] * n_u + np.arange(n_u)).ravel(), shift_sequence(st).ravel()])
        self._diag = np.diag_indices(n_z)
        self._r_z = np.tile(np.asarray(R, float), self.samples.size)
        self._TRT = self.T.T @ (self.r[:, None] * self.T) if input_weight == "absolute" else None
        if variables == "absolute" and input_weight == "increment":     # D U: the increments of U
            Dm = np.eye(n_p * n_u) - np.eye(n_p * n_u, k=-n_u)
            self._DRD = Dm.T @ (self.r[:, None] * Dm)

    def condense(self, pred: StatePrediction, U0: np.ndarray, r: np.ndarray, C: np.ndarray,
                 D: np.ndarray, u_prev: np.ndarray | None = None) -> DenseQP:
        """The QP in ``z`` for ``pred`` (``x^{k+i} = x_free[i] + Gamma[i] z``), the inputs ``U0`` (n_p, n_u)
        at ``z = 0``, the output reference ``r`` (n_p, n_y) and the output map ``C``, ``D``; ``u_prev``
        (n_u,), the input of the previous sample, for R on the increments of the input steps."""
        n_p, n_u = self.n_p, self.n_u
        n_z = self.T.shape[1]
        x_free = pred.x_free
        Y = pred.sensitivity(C, 0, self._cols).reshape(n_p * self.n_y, n_z)
        if D.any():
            Y += np.kron(np.eye(n_p), D) @ self.T
        e0 = (x_free[:n_p] @ C.T + U0 @ D.T - r).reshape(-1)
        qY = Y * self.q[:, None]
        G = Y.T @ qY
        W = qY.T @ e0
        if self.variables == "increment" and self.input_weight == "increment":
            G[self._diag] += self._r_z
        elif self.input_weight == "increment":     # input steps, R on U's increments: D'RD, D'R(D U0 - [u_prev; 0])
            v = self.r * (U0 - np.vstack([u_prev, U0[:-1]])).reshape(-1)
            G += self._DRD
            W[:-n_u] += v[:-n_u] - v[n_u:]
            W[-n_u:] += v[-n_u:]
        else:
            G += self._TRT
            W += self.T.T @ (self.r * U0.reshape(-1))
        m_in = self.A_in.shape[0]
        A = np.empty((m_in + n_p * self.n_c, n_z))
        A[:m_in] = self.A_in
        A[m_in:] = pred.sensitivity(self.Vs, 1, self._cols).reshape(n_p * self.n_c, n_z)
        v_free = (x_free[1:] @ self.Vs.T + self.cs).reshape(-1)
        U_in = np.broadcast_to(U0, (n_p, n_u))[self.samples]
        lower, upper = np.empty(A.shape[0]), np.empty(A.shape[0])
        np.multiply(self.u_lower - U_in, self._u_scale, out=lower[:m_in].reshape(-1, n_u))
        np.multiply(self.u_upper - U_in, self._u_scale, out=upper[:m_in].reshape(-1, n_u))
        np.subtract(self._xs_lo, v_free, out=lower[m_in:])
        np.subtract(self._xs_hi, v_free, out=upper[m_in:])
        return DenseQP(H=G, f=W, A=A, lower=lower, upper=upper, blocks=self.blocks)

    def free_response_sensitivity(self, pred: StatePrediction, Psi: np.ndarray, C: np.ndarray,
                                  D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """How :meth:`condense`'s QP moves when the free response moves by ``Psi[i] e`` (Psi: (n_p+1, n_x, k)).

        The QP is affine in ``x_free``: the linear term becomes ``f + df e`` and the state rows'
        bounds ``lower - dv e``, ``upper - dv e``; returns ``df`` (n_z, k) and ``dv`` (n_p n_c, k).
        The RTI's feedback phase embeds the measured state this way.
        """
        n_p, k = self.n_p, Psi.shape[2]
        Y = pred.sensitivity(C, 0, self._cols).reshape(n_p * self.n_y, -1)
        if D.any():
            Y = Y + np.kron(np.eye(n_p), D) @ self.T
        df = (Y * self.q[:, None]).T @ np.matmul(C, Psi[:n_p]).reshape(n_p * self.n_y, k)
        return df, np.matmul(self.Vs, Psi[1:]).reshape(n_p * self.n_c, k)

    def shift_active_set(self, sense: np.ndarray) -> np.ndarray:
        """The DAQP flags of the previous solution moved one sample on (the warm start of the next)."""
        return sense[self._shift]

    def inputs(self, U0: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The input sequence ``U0 + T z``, shape (n_p, n_u)."""
        Z = np.asarray(z).reshape(-1, self.n_u)
        if self.variables == "absolute":
            return U0 + Z
        dU = np.zeros((self.n_p, self.n_u))
        dU[self.samples] = Z
        return U0 + np.cumsum(dU, axis=0)
