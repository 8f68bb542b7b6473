"""Converged nonlinear MPC: the multiple-shooting NLP solved to convergence by IPOPT, the accuracy reference.

Book chapter: ``book/07_nmpc.ipynb``.

The paper gives its NMPC's weights only (``Q_NMPC = diag(20, 0.01)``, ``R_NMPC = diag(1e-3,
1e-3, 1e-4)``, the SLMPC's ``Ts`` and horizon). :class:`NMPC` solves the NLP of
:mod:`vsa.core.shooting` with IPOPT (exact Hessian, MUMPS), warm-started from the previous
solution shifted by one sample; :class:`vsa.core.rti.RTI` takes one Gauss-Newton step instead.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .checks import integer, positive
from .controller import Diagnostics, relaxed_status
from .prediction import shift_sequence
from .qp import PENALTY_FACTOR, relaxation_weights
from .shooting import Shooting, ShootingSettings

#: IPOPT return statuses counted as solved.
IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class NMPCSettings(ShootingSettings):
    """The options of :class:`NMPC`: those of :class:`~vsa.core.shooting.ShootingSettings` and

    ``max_iter``, IPOPT's limit of a cold solve; ``warm_max_iter``, the limit of a warm-started
    solve, beyond which it is solved again cold (a warm start with a tiny barrier parameter can
    stall when the active set changes); ``obj_scaling``, IPOPT's ``obj_scaling_factor`` (the cost
    is ~1e-2 and its weakest curvature 2e-4: unscaled, IPOPT's tolerance would leave the weakly
    weighted inputs uncertain by ~5e-5 A); ``ipopt_options``, extra IPOPT options as (name, value)
    pairs. ``tol`` is IPOPT's ``tol``.

    Examples
    --------
    >>> PAPER_NMPC.warm_max_iter, PAPER_NMPC.obj_scaling
    (25, 100.0)
    """

    max_iter: int = 100
    warm_max_iter: int = 25
    obj_scaling: float = 100.0
    ipopt_options: tuple = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        set_(self, "max_iter", integer(self.max_iter, "max_iter"))
        set_(self, "warm_max_iter", integer(self.warm_max_iter, "warm_max_iter"))
        set_(self, "obj_scaling", positive(self.obj_scaling, "obj_scaling"))
        pairs = tuple(dict(self.ipopt_options).items())
        if not all(isinstance(k, str) for k, _ in pairs):
            raise ValueError(f"ipopt_options must be (name, value) pairs of IPOPT options, got {self.ipopt_options!r}")
        set_(self, "ipopt_options", pairs)


#: The paper's NMPC tuning for the converged NMPC.
PAPER_NMPC = NMPCSettings()


class NMPC(Shooting):
    """Nonlinear MPC with the paper's NMPC cost, the multiple-shooting NLP solved by IPOPT.

    Variables: the inputs ``u^k ... u^{k+n_p-1}`` and the states ``x^{k+1} ... x^{k+n_p}``, coupled
    by ``x^{i+1} = Phi(x^i, u^i, w)``; the measured state, the reference and ``w`` are parameters
    of the NLP, built once. Each call starts from the previous solution shifted by one sample and
    its multipliers; a failed warm solve is repeated cold; if that fails too, the state rows are
    relaxed as for SLMPC and the RTI (one slack per constrained quantity over the horizon, status
    ``"relaxed"``); if IPOPT fails on that as well, the shifted plan is kept (``"fallback"``).

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> mpc = NMPC(m)
    >>> u = mpc.control(x0, u0, np.tile([-np.pi / 2 + 0.1, 0.0], (20, 1)))
    >>> mpc.name, mpc.diagnostics.status, u.shape
    ('NMPC (IPOPT)', 'optimal', (3,))
    """

    name = "NMPC (IPOPT)"
    backend = "ipopt"          # how the step is computed (vsa.fast has the compiled ones)
    fallback_reason = ""     # why an accelerator was not used (vsa.experiment.make_controller)
    settings_class = NMPCSettings

    def __init__(self, model, settings: NMPCSettings | None = None, **overrides) -> None:
        super().__init__(model, settings, **overrides)
        scale = self._row_scale
        self._cs, self._lo_s, self._hi_s = self.rows.c * scale, self.rows.lower * scale, self.rows.upper * scale
        # (hard, soft) NLPs without / with the disturbance parameter (the latter built when first needed)
        self._nlps = {False: (self._build_nlp(soft=False), self._build_nlp(soft=True))}

    def reset(self) -> None:
        """Forget the trajectory, the multipliers, the disturbance estimates and the diagnostics."""
        super().reset()
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None

    def _shift(self) -> None:
        """One sample on; the new last state is ``Phi`` of the last state and input (a feasible warm start)."""
        X, U = self._X, self._U
        xN = np.asarray(self.Phi(X[-1], U[-1], self._w)).ravel()
        self._X = shift_sequence(X)
        if np.all(np.isfinite(xN)):
            self._X[-1] = xN
        self._U = shift_sequence(U)

    def _build_nlp(self, soft: bool, disturbance: bool = False) -> dict:
        """The NLP, variables per stage ``[u^i, x^{i+1}]`` (then the slacks), parameters ``[x^k, r - d, w]``.

        Hard: the state rows that bound one state are variable bounds, the others general rows.
        Soft: every state row is a general row widened by its group's slack, the objective
        ``J + 2 w sum(s + s^2 / 2)`` (twice the QP's ½-convention), the weight ``w`` a parameter.
        """
        N, nx, nu, ny, nc = self.horizon, self.n_x, self.n_u, self.n_y, self.rows.n_c
        s, V = self.settings, self.rows.V
        x0, rr, up = ca.SX.sym("x0", nx), ca.SX.sym("r", N * ny), ca.SX.sym("u_prev", nu)
        increments = s.input_weight == "increment"      # R on u^i - u^{i-1}, u^{-1} = u_prev
        wd = ca.SX.sym("wd", nx) if disturbance else ca.DM.zeros(nx)
        C, D, Q, R = ca.DM(self.C), ca.DM(self.D), ca.DM(self.Q), ca.DM(self.R)
        Vs, cs = ca.DM(self.layout.Vs), ca.DM(self._cs)
        unit = ((np.count_nonzero(V, axis=1) == 1) & (np.abs(self.rows.c) == 0)
                & np.isclose(np.abs(V).sum(axis=1), 1.0) & (V.sum(axis=1) > 0))
        bound_rows, gen_rows = np.flatnonzero(unit), np.flatnonzero(~unit)
        slack, weight = ca.SX.sym("s", nc), ca.SX.sym("w")
        w, g, lbw, ubw, lbg, ubg = [], [], [], [], [], []
        J, xi, u_before = 0, x0, up
        for i in range(N):
            ui, xn = ca.SX.sym(f"u{i}", nu), ca.SX.sym(f"x{i + 1}", nx)
            e = ca.mtimes(C, xi) + ca.mtimes(D, ui) - rr[i * ny:(i + 1) * ny]
            du = ui - u_before if increments else ui
            J = J + ca.dot(e, Q * e) + ca.dot(du, R * du)
            u_before = ui
            w += [ui, xn]
            lbw.append(self.u_lower)
            ubw.append(self.u_upper)
            xlo, xhi = np.full(nx, -np.inf), np.full(nx, np.inf)
            g.append(self.Phi(xi, ui, wd) - xn)
            lbg.append(np.zeros(nx))
            ubg.append(np.zeros(nx))
            if soft:
                v = ca.mtimes(Vs, xn) + cs
                g += [v - slack, v + slack]
                lbg += [np.full(nc, -np.inf), self._lo_s]
                ubg += [self._hi_s, np.full(nc, np.inf)]
            else:
                for j in bound_rows:
                    k = int(np.flatnonzero(V[j])[0])
                    xlo[k], xhi[k] = max(xlo[k], self.rows.lower[j]), min(xhi[k], self.rows.upper[j])
                if gen_rows.size:
                    g.append(ca.mtimes(Vs[gen_rows, :], xn) + cs[gen_rows])
                    lbg.append(self._lo_s[gen_rows])
                    ubg.append(self._hi_s[gen_rows])
            lbw.append(xlo)
            ubw.append(xhi)
            xi = xn
        p = [x0, rr] + ([wd] if disturbance else []) + ([up] if increments else [])
        if soft:
            w.append(slack)
            lbw.append(np.zeros(nc))
            ubw.append(np.full(nc, np.inf))
            J = J + 2.0 * weight * ca.sum1(slack + 0.5 * slack**2)
            p.append(weight)
        nlp = {"x": ca.vertcat(*w), "p": ca.vertcat(*p), "f": J, "g": ca.vertcat(*g)}
        cold = {"print_level": 0, "sb": "yes", "tol": s.tol, "acceptable_tol": 1e3 * s.tol, "acceptable_iter": 5,
                "max_iter": s.max_iter, "hessian_approximation": "exact", "linear_solver": "mumps",
                "mu_strategy": "monotone", "obj_scaling_factor": s.obj_scaling, **dict(s.ipopt_options)}
        tag = ("nmpc_soft" if soft else "nmpc") + ("_w" if disturbance else "")
        solvers = {"cold": ca.nlpsol(tag + ("" if soft or not s.warm_start else "_cold"), "ipopt", nlp,
                                     {"ipopt": cold, "print_time": False, "error_on_fail": False})}
        if s.warm_start and not soft:
            warm = {**cold, "warm_start_init_point": "yes", "mu_init": 0.1 * s.tol,
                    "max_iter": min(s.max_iter, s.warm_max_iter), "warm_start_bound_push": 1e-9,
                    "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                    "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9,
                    **dict(s.ipopt_options)}
            solvers["warm"] = ca.nlpsol(tag, "ipopt", nlp, {"ipopt": warm, "print_time": False,
                                                           "error_on_fail": False})
        return {"solvers": solvers, "lbw": ca.DM(np.concatenate(lbw)), "ubw": ca.DM(np.concatenate(ubw)),
                "lbg": ca.DM(np.concatenate(lbg)), "ubg": ca.DM(np.concatenate(ubg)), "stage": nu + nx,
                "gstage": nx + (2 * nc if soft else gen_rows.size)}

    def _solve(self, nlp: dict, key: str, p: np.ndarray, w0: np.ndarray, lam_x=None, lam_g=None):
        args = dict(x0=w0, p=p, lbx=nlp["lbw"], ubx=nlp["ubw"], lbg=nlp["lbg"], ubg=nlp["ubg"])
        if lam_x is not None:
            args.update(lam_x0=lam_x, lam_g0=lam_g)
        solver = nlp["solvers"][key]
        sol = solver(**args)
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        return st.get("return_status", "") in IPOPT_OK and bool(np.all(np.isfinite(w))), w, sol, st

    def relaxation_weight(self, x: np.ndarray, r: np.ndarray) -> float:
        """The relaxed NLP's penalty ``w``: ``soft_weight``, or the linear weight of
        :func:`~vsa.core.qp.relaxation_weights` on the Gauss-Newton QP at the stored trajectory."""
        if self.settings.soft_weight is not None:
            return self.settings.soft_weight
        qp, _, _ = self.condense(*self.linearize(), x, r)
        if not (np.all(np.isfinite(qp.H)) and np.all(np.isfinite(qp.f))):
            return PENALTY_FACTOR
        return relaxation_weights(qp)[0]

    def _store(self, w: np.ndarray, x: np.ndarray, stage: int) -> None:
        W = w[:self.horizon * stage].reshape(self.horizon, stage)
        self._U, self._X = W[:, :self.n_u].copy(), np.vstack([x, W[:, self.n_u:self.n_u + self.n_x]])

    def _iterate(self, x: np.ndarray, r: np.ndarray, iterations: int) -> Diagnostics:
        N = self.horizon
        with_w = self.disturbance is not None
        if with_w not in self._nlps:
            self._nlps[True] = (self._build_nlp(soft=False, disturbance=True),
                                self._build_nlp(soft=True, disturbance=True))
        nlp, soft = self._nlps[with_w]
        t0 = time.perf_counter()
        p = np.concatenate([x, self._tracked(r).reshape(-1)] + ([self._w] if with_w else [])
                           + ([self._u_prev] if self.settings.input_weight == "increment" else []))
        warm = self.settings.warm_start and self._lam_g is not None
        lam = ((shift_sequence(self._lam_x.reshape(N, nlp["stage"])).reshape(-1),
                shift_sequence(self._lam_g.reshape(N, nlp["gstage"])).reshape(-1)) if warm else (None, None))
        w0 = np.hstack([self._U, self._X[1:]]).reshape(-1)
        ok, w, sol, st = self._solve(nlp, "warm" if warm else "cold", p, w0, *lam)
        iters, qp_status = int(st.get("iter_count", 0)), st.get("return_status", "")
        if not ok and warm:            # retry cold before relaxing
            ok, w, sol, st = self._solve(nlp, "cold", p, w0)
            iters, qp_status = iters + int(st.get("iter_count", 0)), st.get("return_status", "")
        t1 = time.perf_counter()
        status, slack = "optimal", 0.0
        if ok:
            self._store(w, x, nlp["stage"])
            self._lam_x, self._lam_g = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel()
        else:
            s0 = np.max(self.rows.violation(self._X[1:]) * self._row_scale, axis=0) + 1e-3
            ok, w, sol, st = self._solve(soft, "cold", np.append(p, self.relaxation_weight(x, r)),
                                         np.concatenate([w0, s0]))
            iters += int(st.get("iter_count", 0))
            qp_status = f"{qp_status}; relaxed: {st.get('return_status', '')}"
            if ok:
                self._store(w, x, soft["stage"])
                status, slack = "relaxed", float(np.max(w[N * soft["stage"]:], initial=0.0))
            else:
                status = "fallback"
                self._U = np.clip(self._U, self.u_lower, self.u_upper)
            self._lam_x = self._lam_g = None
        obj = self.cost(self._X, np.clip(self._U, self.u_lower, self.u_upper), r) if status != "fallback" \
            else float("nan")
        return Diagnostics(status=relaxed_status(status, slack), qp_status=qp_status, iterations=iters, slack=slack,
                           objective=obj, times={"solve": t1 - t0, "soften": time.perf_counter() - t1})
