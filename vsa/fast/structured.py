"""SLMPC's QP in stage-wise (sparse) form, solved by HPIPM: O(n_p) per iteration for long horizons.

Book chapter: ``book/10_sampling_time.ipynb``.

The condensed QP of :mod:`vsa.core.qp` eliminates the states: its Hessian is dense in the
``n_p n_u`` increments, formed in ``O(n_p^2)`` and solved in ``O(n_p^3)``. :class:`StructuredSLMPC`
poses the *same* QP with the states kept, one stage per sample, for HPIPM (a Riccati-based
interior-point method) through CasADi's ``conic("hpipm")``. The increments are the inputs of the
augmented state ``s = [x; u^-]`` (the previous input): ``x+ = A_d x + B_d (u^- + δu) + K_d``,
``u^-+ = u^- + δu``; the input bounds are bounds on ``u^-``, the state rows (scaled to unit range
as in the dense QP) stage constraints. The relaxation of :func:`vsa.core.qp.soften` keeps the
stage structure: its slacks, one per constrained quantity over the horizon, are chosen at stage
0 and carried as extra states held constant.

CasADi's HPIPM interface wants the variables stage by stage, ``[u_0, x_1, u_1, ..., u_{N-1}, x_N]``
(the measured ``x_0`` is none: ``nx[0] = 0``), the rows ``[dyn_0, dyn_1, g_1, ..., dyn_{N-1}, g_{N-1},
g_N]`` with the dynamics written ``A x_k + B u_k - x_{k+1} = -b``, and both triangles of ``H``.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..core.checks import weights
from ..core.controller import Diagnostics, control_arguments, relaxed_status, settings_with
from ..core.prediction import shift_sequence
from ..core.qp import PENALTY_FACTOR, QPLayout, row_scale
from ..core.slmpc import SLMPC, SLMPCSettings

#: HPIPM's return flags (``hpipm_common.h``). HPIPM has no infeasibility certificate: an
#: infeasible QP ends at the iteration limit or the minimum step.
HPIPM_STATUS = {0: "optimal", 1: "iteration_limit", 2: "min_step", 3: "nan_solution",
                4: "inconsistent_equality"}

#: HPIPM options (CasADi's ``hpipm`` dictionary). Measured on the VSA QPs (n_p = 20 ... 160, constraints
#: active): 11-22 iterations, the first input equal to DAQP's to 1e-10 A; tighter is not reached.
HPIPM_OPTIONS = {"mode": "speed", "iter_max": 50, "res_g_max": 1e-11, "res_b_max": 1e-11, "res_d_max": 1e-11,
                 "res_m_max": 1e-11}

#: HPIPM's mode for the relaxed QP (``"speed"`` stalls on the relaxations of infeasible QPs).
SOFT_MODE = "robust"

#: The bound CasADi's interface gives every variable without one (its ``inf`` option; the default
#: 1e8 keeps the complementarity residual from tight tolerances). A solution reaching half of it is an error.
INF = 1e4

_SOFT_NORMAL = 1e4      # the relaxed cost is divided down to this largest weight (tolerances are absolute)


@dataclass(frozen=True)
class StageQP:
    """SLMPC's QP in stage form (:meth:`StructuredSLMPC.stages`), the same data at every stage 1 ... N-1.

    Stage 0 starts at the fixed ``s_0``: its inputs ``u_0`` (nu0) give ``s_1 = B0 u_0 + b0``.
    """

    B0: np.ndarray      # (n_s, nu0): s_1 = B0 u_0 + b0
    b0: np.ndarray
    A: np.ndarray       # (n_s, n_s): s_{k+1} = A s_k + B u_k + b
    B: np.ndarray       # (n_s, n_u)
    b: np.ndarray
    Cg: np.ndarray      # (n_g, n_s): lg <= Cg s_k <= ug, k = 1 ... N
    lg: np.ndarray
    ug: np.ndarray
    R0: np.ndarray      # stage-0 cost ½ u'R0 u + r0'u
    r0: np.ndarray
    Q: np.ndarray       # stage cost ½ s'Qs + u'Ss + ½ u'Ru + q_k's + r_k'u (x_N has none)
    S: np.ndarray
    R: np.ndarray
    q: np.ndarray       # (N-1, n_s)
    r: np.ndarray       # (N-1, n_u)
    lbs: np.ndarray     # bounds of s_1 ... s_N and u_0
    ubs: np.ndarray
    lbu0: np.ndarray
    ubu0: np.ndarray

    def free_response(self) -> np.ndarray:
        """The states ``s_1 ... s_{N-1}`` with every input zero, shape (N-1, n_s)."""
        X, s = np.empty((self.q.shape[0], self.b0.size)), self.b0
        for k in range(X.shape[0]):
            X[k], s = s, self.A @ s + self.b
        return X

    def cost(self, V: np.ndarray, X: np.ndarray) -> float:
        """The cost without its constant of the inputs ``V`` (N, nu0) and the states ``X`` (N-1, n_s) they give."""
        v0, v = V[0], V[1:]
        return float(0.5 * v0 @ self.R0 @ v0 + self.r0 @ v0 + np.sum(X * (0.5 * X @ self.Q.T + v @ self.S + self.q))
                     + np.sum(v * (0.5 * v @ self.R.T + self.r)))

    def soften(self, n_c: int, weight: float, quadratic_weight: float) -> StageQP:
        """:func:`vsa.core.qp.soften` in stage form: slacks ``σ >= 0`` (n_c), inputs at stage 0, then states.

        Each row ``lg <= c's <= ug`` becomes ``c's - σ_j <= ug`` and ``c's + σ_j >= lg``; the cost
        gains ``weight σ + ½ quadratic_weight σ'σ``.
        """
        n_s, nu0 = self.B0.shape
        I, Z = np.eye(n_c), np.zeros

        def cat(a: np.ndarray, value: float) -> np.ndarray:
            return np.concatenate([a, np.full(a.shape[:-1] + (n_c,), value)], axis=-1)

        Q = np.zeros((n_s + n_c, n_s + n_c))
        Q[:n_s, :n_s] = self.Q
        inf = np.full(n_c, np.inf)
        return StageQP(
            B0=np.block([[self.B0, Z((n_s, n_c))], [Z((n_c, nu0)), I]]), b0=cat(self.b0, 0.0),
            A=np.block([[self.A, Z((n_s, n_c))], [Z((n_c, n_s)), I]]),
            B=np.vstack([self.B, Z((n_c, self.B.shape[1]))]), b=cat(self.b, 0.0),
            Cg=np.block([[self.Cg, -I], [self.Cg, I]]), lg=np.concatenate([-inf, self.lg]),
            ug=np.concatenate([self.ug, inf]),
            R0=np.block([[self.R0, Z((nu0, n_c))], [Z((n_c, nu0)), quadratic_weight * I]]),
            r0=cat(self.r0, weight), Q=Q, S=np.hstack([self.S, Z((self.S.shape[0], n_c))]), R=self.R,
            q=cat(self.q, 0.0), r=self.r, lbs=cat(self.lbs, 0.0), ubs=cat(self.ubs, np.inf),
            lbu0=cat(self.lbu0, 0.0), ubu0=cat(self.ubu0, np.inf))

    def dense_scales(self) -> tuple[float, float]:
        """``(max|diag H|, ||f||_inf)`` of the condensed QP, in O(N).

        ``f``, the gradient at ``u = 0``: the free response forward, its adjoint backward. The
        diagonal of ``H``: the block of ``u_0``, the largest (its effect lasts longest), forward.
        """
        N, xs = self.q.shape[0] + 1, self.free_response()
        H00, Phi = self.R0.copy(), self.B0
        for _ in range(1, N):
            H00 += Phi.T @ self.Q @ Phi
            Phi = self.A @ Phi
        lam, fmax = np.zeros(self.b0.size), 0.0
        for k in range(N - 1, 0, -1):          # x_k = xs[k-1]
            fmax = max(fmax, float(np.max(np.abs(self.S @ xs[k - 1] + self.r[k - 1] + self.B.T @ lam))))
            lam = self.Q @ xs[k - 1] + self.q[k - 1] + self.A.T @ lam
        fmax = max(fmax, float(np.max(np.abs(self.r0 + self.B0.T @ lam))))
        return float(np.max(np.abs(np.diag(H00)))), fmax


class _HPIPM:
    """HPIPM for one stage structure: N stages, states n_s, inputs n_u (nu0 at stage 0), n_g rows a stage."""

    def __init__(self, N: int, n_s: int, n_u: int, nu0: int, n_g: int, options: dict) -> None:
        self.N, self.n_s, self.n_u, self.nu0, self.n_g = N, n_s, n_u, nu0, n_g
        M = N - 1
        nv, nr = nu0 + M * (n_s + n_u) + n_s, N * n_s + N * n_g
        k = np.arange(1, N)
        off_s = np.concatenate([nu0 + (k - 1) * (n_s + n_u), [nv - n_s]])       # x_1 ... x_N
        off_u = nu0 + (k - 1) * (n_s + n_u) + n_s                                 # u_1 ... u_{N-1}
        off_dyn = np.concatenate([[0], n_s + (k - 1) * (n_s + n_g)])               # dyn_0 ... dyn_{N-1}
        off_g = np.concatenate([off_dyn[1:] + n_s, [nr - n_g]])                   # g_1 ... g_N
        # the nonzeros of A and H gathered from small "theta" vectors of the stage blocks
        self._a_parts = {"B0": n_s * nu0, "A": n_s * n_s, "B": n_s * n_u, "Cg": n_g * n_s, "m1": 1}
        self._h_parts = {"R0": nu0 * nu0, "Q": n_s * n_s, "S": n_u * n_s, "R": n_u * n_u}
        a0, h0 = self._offsets(self._a_parts), self._offsets(self._h_parts)
        trip: list = []

        def block(r0, c0, nr_, nc_, s0, transposed=False):
            i, j = np.arange(nr_)[None, :, None], np.arange(nc_)[None, None, :]
            r0, c0 = np.asarray(r0)[:, None, None], np.asarray(c0)[:, None, None]
            src = s0 + (j * nr_ + i if transposed else i * nc_ + j)
            shape = np.broadcast_shapes(r0.shape, i.shape, j.shape)
            trip.append([np.broadcast_to(v, shape).ravel() for v in (r0 + i, c0 + j, src)])

        block([0], [0], n_s, nu0, a0["B0"])
        block(off_dyn[1:], off_s[:-1], n_s, n_s, a0["A"])
        block(off_dyn[1:], off_u, n_s, n_u, a0["B"])
        trip.append([(off_dyn[:, None] + np.arange(n_s)).ravel(), (off_s[:, None] + np.arange(n_s)).ravel(),
                     np.full(N * n_s, a0["m1"])])                                # -I on x_{k+1} in dyn_k
        if n_g:
            block(off_g, off_s, n_g, n_s, a0["Cg"])
        self._perm_a, sp_a = self._sparsity(trip, nr, nv)
        trip = []
        block([0], [0], nu0, nu0, h0["R0"])
        block(off_s[:-1], off_s[:-1], n_s, n_s, h0["Q"])
        block(off_u, off_s[:-1], n_u, n_s, h0["S"])
        block(off_s[:-1], off_u, n_s, n_u, h0["S"], transposed=True)
        block(off_u, off_u, n_u, n_u, h0["R"])
        self._perm_h, sp_h = self._sparsity(trip, nv, nv)
        self.solver = ca.conic("hpipm_qp", "hpipm", {"h": sp_h, "a": sp_a},
                               {"N": N, "nx": [0] + [n_s] * N, "nu": [nu0] + [n_u] * M + [0],
                                "ng": [0] + [n_g] * N, "hpipm": options, "print_time": False,
                                "error_on_fail": False, "inf": INF})
        self._ins = [np.zeros(n) for n in (sp_h.nnz(), nv, sp_a.nnz(), nr, nr, nv, nv, nv, nv, nr)]
        self._outs = [np.zeros(n) for n in (nv, 1, nr, nv)]        # x, cost, lam_a, lam_x
        self.views = {}       # [u_0 | (x_k, u_k), k = 1 ... N-1 | x_N] and [dyn_0 | (dyn_k, g_k) | g_N]
        for name, vec in (("g", self._ins[1]), ("lbx", self._ins[5]), ("ubx", self._ins[6]),
                          ("x", self._outs[0])):
            mid = vec[nu0:nv - n_s].reshape(M, n_s + n_u)
            self.views[name] = (vec[:nu0], mid[:, :n_s], mid[:, n_s:], vec[nv - n_s:])
        for name, vec in (("lba", self._ins[3]), ("uba", self._ins[4])):
            mid = vec[n_s:nr - n_g].reshape(M, n_s + n_g)
            self.views[name] = (vec[:n_s], mid[:, :n_s], mid[:, n_s:], vec[nr - n_g:])

    @staticmethod
    def _offsets(parts: dict) -> dict:
        return dict(zip(parts, np.concatenate([[0], np.cumsum(list(parts.values()))[:-1]]).tolist()))

    @staticmethod
    def _sparsity(trip: list, nr: int, nc: int) -> tuple[np.ndarray, ca.Sparsity]:
        rows, cols, src = (np.concatenate(v) for v in zip(*trip))
        order = np.lexsort((rows, cols))                  # column-major, as CasADi stores nonzeros
        return src[order], ca.Sparsity.triplet(nr, nc, rows[order].tolist(), cols[order].tolist())

    def solve(self, st: StageQP, scale: float) -> tuple[int, int, np.ndarray]:
        """Pack ``st`` (its cost times ``scale``) and run HPIPM: ``(flag, iterations, variables)``."""
        h, g, a, lba, uba, lbx, ubx = self._ins[:7]
        np.take(np.concatenate([st.B0.ravel(), st.A.ravel(), st.B.ravel(), st.Cg.ravel(), [-1.0]]),
                self._perm_a, out=a)
        np.take(scale * np.concatenate([st.R0.ravel(), st.Q.ravel(), st.S.ravel(), st.R.ravel()]),
                self._perm_h, out=h)
        g0, gs, gu, gN = self.views["g"]
        g0[:], gs[:], gu[:], gN[:] = scale * st.r0, scale * st.q, scale * st.r, 0.0
        for name, u0, s in (("lbx", st.lbu0, st.lbs), ("ubx", st.ubu0, st.ubs)):
            v0, vs, vu, vN = self.views[name]
            v0[:], vs[:], vu[:], vN[:] = u0, s, np.inf if name == "ubx" else -np.inf, s
        for name, limit in (("lba", st.lg), ("uba", st.ug)):
            d0, dk, gk, gN = self.views[name]
            d0[:], dk[:], gk[:], gN[:] = -st.b0, -st.b, limit, limit
        # A fresh buffer per call: CasADi 3.8's HPIPM keeps state in a re-used FunctionBuffer's work
        # memory and returns wrong solutions from the second call on (the DM call is right).
        buf, run = self.solver.buffer()
        for i, v in enumerate(self._ins):
            buf.set_arg(i, memoryview(v))
        for i, v in enumerate(self._outs):
            buf.set_res(i, memoryview(v))
        run()
        stats = buf.stats()
        return int(stats.get("return_status", -1)), int(stats.get("iter_count", 0)), self._outs[0]

    def inputs(self) -> np.ndarray:
        """The last solution's inputs, shape (N, nu0) (stages 1 ... N-1 padded with zeros)."""
        u0, _, u_mid, _ = self.views["x"]
        V = np.zeros((self.N, self.nu0))
        V[0], V[1:, :self.n_u] = u0, u_mid
        return V

    def states(self) -> np.ndarray:
        """The last solution's states ``s_1 ... s_{N-1}``, shape (N-1, n_s) (a view of the buffer)."""
        return self.views["x"][1]


class StructuredSLMPC(SLMPC):
    """:class:`~vsa.core.slmpc.SLMPC` with its QP solved stage-wise by HPIPM: no dense matrix, O(n_p) memory.

    The same QP, relaxation and statuses as the dense SLMPC (``tests/test_structured.py``): the hard
    QP, and when HPIPM does not solve it the exact-penalty relaxation with the weights of
    :func:`vsa.core.qp.relaxation_weights` (computed in stage form); else the previous plan. Every
    increment is free (no ``blocks``); the solver is HPIPM (``solver="daqp"``, the default, only) and
    starts cold (``warm_start`` has no effect).
    The relaxed QP's solver is built at its first use; :attr:`layout`, the dense QP's, only when asked
    for (``build_qp``, comparisons). CasADi's HPIPM interface takes O(n_p^2) to build its block pattern
    (0.2 s at n_p = 200, ~20 s at 2000); the memory is O(n_p).

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> mpc = StructuredSLMPC(m, horizon=200)
    >>> u = mpc.control(x0, u0, np.tile([-np.pi / 2 + 0.1, 0.0], (200, 1)))
    >>> mpc.diagnostics.status, mpc.backend
    ('optimal', 'hpipm')
    """

    backend = "hpipm"

    def __init__(self, model, settings: SLMPCSettings | None = None, **overrides) -> None:
        self.settings = s = settings_with(settings, SLMPCSettings, overrides)
        if s.blocks is not None:
            raise ValueError("blocks: StructuredSLMPC frees every increment; use SLMPC(blocks=...)")
        if s.solver != "daqp":
            raise ValueError(f"solver: StructuredSLMPC is solved by HPIPM, got solver={s.solver!r}")
        self.model, self.Ts, self.horizon = model, s.Ts, s.horizon
        self._q = np.array(weights(s.Q, model.n_y, "Q", strict=False))
        self._r = np.array(weights(s.R, model.n_u, "R", strict=True))
        rows = model.state_constraints
        scale = row_scale(rows.lower, rows.upper)
        self._Vs, cs = rows.V * scale[:, None], rows.c * scale
        self._glo, self._ghi = rows.lower * scale - cs, rows.upper * scale - cs
        self._solvers: dict = {}
        self._solver(False)
        self.reset()

    @functools.cached_property
    def layout(self) -> QPLayout:
        """The dense QP's layout (built on first use; refused for horizons too long for a dense QP)."""
        s, m = self.settings, self.model
        return QPLayout(s.horizon, self._q, self._r, m.state_constraints, m.u_lower, m.u_upper,
                        input_weight=s.input_weight)

    def _solver(self, soft: bool) -> _HPIPM:
        if soft not in self._solvers:
            m, n_c = self.model, self._Vs.shape[0]
            extra, options = (n_c, {**HPIPM_OPTIONS, "mode": SOFT_MODE}) if soft else (0, HPIPM_OPTIONS)
            self._solvers[soft] = _HPIPM(self.horizon, m.n_x + m.n_u + extra, m.n_u, m.n_u + extra,
                                         n_c * (2 if soft else 1), options)
        return self._solvers[soft]

    def stages(self, A_d: np.ndarray, B_d: np.ndarray, K_d: np.ndarray, x: np.ndarray, u_prev: np.ndarray,
               r: np.ndarray) -> StageQP:
        """The δu-QP of :meth:`condense` in stage form, for the reference ``r`` (horizon, n_y) as tracked."""
        m, N = self.model, self.horizon
        n_x, n_u, n_y = m.n_x, m.n_u, m.n_y
        A = np.block([[A_d, B_d], [np.zeros((n_u, n_x)), np.eye(n_u)]])
        B, b = np.vstack([B_d, np.eye(n_u)]), np.concatenate([K_d, np.zeros(n_u)])
        s0 = np.concatenate([x, u_prev])
        E, F, W, R_inc = np.hstack([m.C, m.D]), m.D, self._q, self._r       # y = C x + D (u^- + δu)
        if self.settings.input_weight == "absolute":                          # + ½ u'Ru, u = u^- + δu
            E = np.vstack([E, np.hstack([np.zeros((n_u, n_x)), np.eye(n_u)])])
            F, W, R_inc = np.vstack([F, np.eye(n_u)]), np.concatenate([W, self._r]), np.zeros(n_u)
        rho = np.zeros((N, W.size))
        rho[:, :n_y] = r
        S, lin_s, lin_u = F.T @ (W[:, None] * E), -(rho * W) @ E, -(rho * W) @ F
        R = F.T @ (W[:, None] * F) + np.diag(R_inc)
        free, Cg = np.full(n_u, np.inf), np.hstack([self._Vs, np.zeros((self._Vs.shape[0], n_u))])
        return StageQP(B0=B, b0=A @ s0 + b, A=A, B=B, b=b, Cg=Cg, lg=self._glo, ug=self._ghi, R0=R,
                       r0=S @ s0 + lin_u[0], Q=E.T @ (W[:, None] * E), S=S, R=R, q=lin_s[1:], r=lin_u[1:],
                       lbs=np.concatenate([np.full(n_x, -np.inf), m.u_lower]),
                       ubs=np.concatenate([np.full(n_x, np.inf), m.u_upper]), lbu0=-free, ubu0=free)

    def _status(self, flag: int, v: np.ndarray) -> str:
        status = HPIPM_STATUS.get(flag, f"hpipm_flag_{flag}")
        if status == "optimal" and not np.all(np.isfinite(v)):
            return "error: non-finite solution"
        if status == "optimal" and np.max(np.abs(v), initial=0.0) > 0.5 * INF:
            return "error: artificial bound reached"
        return status

    def control(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray) -> np.ndarray:
        """One SLMPC step, solved by HPIPM: the input ``u^k`` (n_u,), as :meth:`SLMPC.control`."""
        t0 = time.perf_counter()
        m, N = self.model, self.horizon
        x, u_prev, r = control_arguments(m, N, x, u_prev, r)
        A_c, B_c, K = self.linearize_at(x, u_prev)
        t1 = time.perf_counter()
        A_d, B_d, K_d = self.discretize_model(A_c, B_c, K)
        t2 = time.perf_counter()
        if self.output_disturbance is not None:
            r = r - self.output_disturbance
        st = self.stages(A_d, B_d, K_d, x, u_prev, r)
        t3 = time.perf_counter()
        hp = self._solver(False)
        flag, iters, v = hp.solve(st, 1.0)
        qp_status, status, slack = self._status(flag, v), "optimal", 0.0
        if qp_status != "optimal":
            h, f = st.dense_scales()
            w_quad = self.settings.soft_weight or PENALTY_FACTOR * (1.0 + h)
            w = max(w_quad, PENALTY_FACTOR * (1.0 + h + f))         # vsa.core.qp.relaxation_weights
            hp, scale = self._solver(True), 1.0 / max(1.0, max(w, w_quad) / _SOFT_NORMAL)
            flag, it, v = hp.solve(st.soften(self._Vs.shape[0], w, w_quad), scale)
            qp_status, iters = self._status(flag, v), iters + it
            status, slack = ("relaxed", float(np.max(hp.inputs()[0, m.n_u:], initial=0.0))) \
                if qp_status == "optimal" else ("fallback", 0.0)
        t4 = time.perf_counter()
        if status == "fallback":
            plan = shift_sequence(self.plan) if self.plan is not None else np.tile(u_prev, (N, 1))
            objective = float("nan")
        else:
            dU = hp.inputs()[:, :m.n_u]
            plan = u_prev + np.cumsum(dU, axis=0)
            n_s = st.b0.size                        # the dense QP's ½ z'Hz + f'z: J(z) - J(0)
            objective = st.cost(dU, hp.states()[:, :n_s]) - st.cost(0 * dU, st.free_response())
        self.plan = np.clip(plan, m.u_lower, m.u_upper)
        self.diagnostics = Diagnostics(status=relaxed_status(status, slack), qp_status=qp_status,
                                       iterations=iters, slack=slack, objective=objective,
                                       times={"linearize": t1 - t0, "discretize": t2 - t1, "stages": t3 - t2,
                                              "solve": t4 - t3, "total": time.perf_counter() - t0})
        return self.plan[0].copy()
