"""vsa.core.qp: the one condensing against the textbook eqs. (13)-(22), the two solvers, the relaxation."""
import numpy as np
import pytest

import vsa.core.qp as qpmod
from vsa.core.discretize import discretize
from vsa.core.linearize import linearize
from vsa.core.model import VSAModel
from vsa.core.prediction import delta_matrix, increment_prediction, prediction_matrices
from vsa.core.qp import (
    CVXPY_STATUS,
    DAQP_STATUS,
    CvxpyQP,
    DenseQP,
    QPLayout,
    QPSolution,
    active_set,
    penalty_scale,
    relaxation_weights,
    soften,
    solve_daqp,
    solve_relaxed,
)

N_P, Q, R = 20, (100.0, 0.1), (1e-3, 1e-3, 1e-1)


@pytest.fixture(scope="module")
def setup():
    m = VSAModel()
    x, u = m.equilibrium(np.deg2rad(-80))
    x = x + np.array([0.03, 0.2, 5.0, 0.01, -0.01, 0.5, -0.3])
    lin = linearize(m, x, u)
    A_d, B_d, K_d = discretize(lin.A_c, lin.B_c, lin.K, 0.01)
    r = np.column_stack([np.full(N_P, np.deg2rad(-70)), np.zeros(N_P)])
    return m, x, u, A_d, B_d, K_d, r


def layout(m, **kw):
    return QPLayout(N_P, Q, R, m.state_constraints, m.u_lower, m.u_upper, **kw)


def condensed(setup, x=None, r=None, **kw):
    m, x0, u, A_d, B_d, K_d, r0 = setup
    lay = layout(m, **kw)
    pred = increment_prediction(A_d, B_d, K_d, x0 if x is None else x, u, N_P)
    return lay, lay.condense(pred, np.broadcast_to(u, (N_P, 3)), r0 if r is None else r, m.C, m.D)


def textbook(setup, input_weight):
    """Eqs. (13)-(22) written term by term: e = P x + H(ubar + Δ δu) + E K_d - r, x~ = P_x x + H_x(...) + E_x K_d."""
    m, x, u, A_d, B_d, K_d, r = setup
    pr = prediction_matrices(A_d, B_d, m.C, m.D, N_P)
    Dl, ubar = delta_matrix(N_P, 3), np.tile(u, N_P)
    Qm, Rm = np.diag(np.tile(Q, N_P)), np.diag(np.tile(R, N_P))
    e0 = pr.P @ x + pr.H @ ubar + pr.E @ K_d - r.ravel()
    HD = pr.H @ Dl
    if input_weight == "increment":              # G_Δ = Δ'H'QHΔ + R_δu
        G, W = HD.T @ Qm @ HD + Rm, HD.T @ Qm @ e0
    else:                                        # the printed (19): G_Δ = Δ'(H'QH + R)Δ
        G = Dl.T @ (pr.H.T @ Qm @ pr.H + Rm) @ Dl
        W = Dl.T @ (pr.H.T @ Qm @ e0 + Rm @ ubar)
    rows = m.state_constraints
    sc, us = 1 / (rows.upper - rows.lower), 1 / (m.u_upper - m.u_lower)
    V = np.kron(np.eye(N_P), rows.V * sc[:, None])
    Uk = V @ (pr.P_x[7:] @ x + pr.E_x[7:] @ K_d + pr.H_x[7:] @ ubar) + np.tile(rows.c * sc, N_P)
    A = np.vstack([Dl * np.tile(us, N_P)[:, None], V @ pr.H_x[7:] @ Dl])
    lo = np.concatenate([np.tile((m.u_lower - u) * us, N_P), np.tile(rows.lower * sc, N_P) - Uk])
    hi = np.concatenate([np.tile((m.u_upper - u) * us, N_P), np.tile(rows.upper * sc, N_P) - Uk])
    return DenseQP(G, W, A, lo, hi)


@pytest.mark.parametrize("input_weight", ["increment", "absolute"])
def test_condensing_equals_the_textbook_equations(setup, input_weight):
    _, qp = condensed(setup, input_weight=input_weight)
    ref = textbook(setup, input_weight)
    for name in ("H", "f", "A", "lower", "upper"):
        np.testing.assert_allclose(getattr(qp, name), getattr(ref, name), rtol=1e-10, atol=1e-12)


def test_daqp_and_cvxpy_agree_with_constraints_active(setup):
    _, qp = condensed(setup)
    a, b = solve_daqp(qp), CvxpyQP().solve(qp)
    assert a.status == b.status == "optimal" and np.count_nonzero(active_set(a.lam)) > 0
    np.testing.assert_allclose(a.z, b.z, atol=1e-6)
    assert qp.max_violation(a.z) < 1e-8 and a.objective == pytest.approx(qp.objective(a.z), rel=1e-9)


def test_printed_eq19_is_a_change_of_variables_of_eq17(setup):
    """R on the inputs in δu has the minimizer of the u-form (17); R on the increments does not."""
    m, x, u, A_d, B_d, K_d, r = setup
    pr = prediction_matrices(A_d, B_d, m.C, m.D, N_P)
    q, rr = np.tile(Q, N_P), np.tile(R, N_P)
    e_free = pr.P @ x + pr.E @ K_d - r.ravel()
    u_form = DenseQP(pr.H.T @ (q[:, None] * pr.H) + np.diag(rr), pr.H.T @ (q * e_free), np.eye(3 * N_P),
                     np.tile(m.u_lower, N_P), np.tile(m.u_upper, N_P))
    uu = solve_daqp(u_form).z
    for weight, same in (("absolute", True), ("increment", False)):
        lay, qp = condensed(setup, input_weight=weight)
        inp = lay.blocks["input"]
        du = solve_daqp(DenseQP(qp.H, qp.f, qp.A[inp], qp.lower[inp], qp.upper[inp])).z
        gap = np.max(np.abs(lay.inputs(u, du).ravel() - uu))
        assert gap < 1e-6 if same else gap > 1e-2


def test_move_blocking_is_the_dense_qp_in_fewer_variables(setup):
    """blocks: z = M w with M selecting the increments at the blocks' first samples."""
    m, x, u, *_ = setup
    blocks = (1, 2, 3, 4, 10)
    lay_b, qp_b = condensed(setup, blocks=blocks)
    _, qp = condensed(setup)
    starts = np.concatenate([[0], np.cumsum(blocks)[:-1]])
    M = np.kron(np.eye(N_P)[:, starts], np.eye(3))
    np.testing.assert_allclose(qp_b.H, M.T @ qp.H @ M, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(qp_b.f, M.T @ qp.f, rtol=1e-10, atol=1e-12)
    st, st_b = qp.blocks["state"], qp_b.blocks["state"]
    np.testing.assert_allclose(qp_b.A[st_b], qp.A[st] @ M, rtol=1e-10, atol=1e-12)
    in_rows = (starts[:, None] * 3 + np.arange(3)).ravel()          # one input row per block
    np.testing.assert_allclose(qp_b.A[qp_b.blocks["input"]], (qp.A[qp.blocks["input"]] @ M)[in_rows])
    w = solve_daqp(qp_b).z
    np.testing.assert_allclose(lay_b.inputs(u, w), u + np.cumsum((M @ w).reshape(N_P, 3), axis=0), atol=1e-14)
    lay_b.shift_active_set(np.zeros(qp_b.A.shape[0], dtype=np.intc))


def test_shift_active_set_moves_every_group_one_sample(setup):
    lay = layout(setup[0])
    sense = np.zeros(lay.blocks["state"].stop, dtype=np.intc)
    sense[3], sense[lay.blocks["state"].start + 5] = 1, 3      # input block 1, state stage 1
    s = lay.shift_active_set(sense)
    assert s[0] == 1 and s[3] == 0 and s[lay.blocks["state"].start] == 3
    assert np.count_nonzero(s) == 2


def test_free_response_sensitivity_is_the_difference_of_two_condensings(setup):
    m, x, u, A_d, B_d, K_d, r = setup
    lay = layout(m, variables="absolute", input_weight="absolute")
    pred = increment_prediction(A_d, B_d, K_d, x, u, N_P)
    U0 = np.tile(u, (N_P, 1))
    base = lay.condense(pred, U0, r, m.C, m.D)
    Psi = np.random.default_rng(0).standard_normal((N_P + 1, 7, 2))
    e = np.array([0.3, -0.7])
    moved = type(pred)(pred.x_free + Psi @ e, steps=pred.steps)
    df, dv = lay.free_response_sensitivity(pred, Psi, m.C, m.D)
    qp2 = lay.condense(moved, U0, r, m.C, m.D)
    np.testing.assert_allclose(qp2.f, base.f + df @ e, rtol=1e-10, atol=1e-12)
    st = lay.blocks["state"]
    np.testing.assert_allclose(qp2.lower[st], base.lower[st] - dv @ e, rtol=1e-10, atol=1e-12)


# --- solver statuses, the cold retry, the relaxation ------------------------------------
def test_every_daqp_exit_flag_is_mapped(monkeypatch):
    assert set(DAQP_STATUS) == set(range(-8, 5)) - {0}          # DAQP's constants.h
    qp = DenseQP(np.eye(1), np.array([-2.0]), np.eye(1), np.array([-1.0]), np.array([1.0]))
    for flag, name in [*DAQP_STATUS.items(), (99, "daqp_exitflag_99")]:
        monkeypatch.setattr(qpmod.daqp, "solve", lambda *a, _f=flag, **k: (np.ones(1), 0.0, _f, {}))
        sol = solve_daqp(qp)
        assert sol.status == name and sol.ok == (flag in (1, 2, 3)) and sol.inexact == (flag == 4)
    monkeypatch.undo()
    assert not solve_daqp(qp).warm_started and solve_daqp(qp, np.array([1], dtype=np.intc)).warm_started


def test_soften_keeps_a_feasible_solution_and_relaxes_an_infeasible_one(setup):
    lay, qp = condensed(setup)
    hard = solve_daqp(qp)
    soft = solve_daqp(soften(qp, lay.groups, relaxation_weights(qp)[0]))
    np.testing.assert_allclose(soft.z[:qp.n], hard.z, atol=1e-6)
    assert np.max(soft.z[qp.n:]) < 1e-8
    # motor 1 at 60 rad/s: no current brakes it below 5 rad/s within a sample (at most
    # K_m I_max Ts / J_m = 21.7 rad/s): the hard QP is infeasible, its relaxation is not
    x_bad = setup[1].copy()
    x_bad[5] = 60.0
    _, bad = condensed(setup, x=x_bad)
    assert solve_daqp(bad).status == "infeasible"
    res = solve_relaxed(bad, lay.groups, solve_daqp(bad), solve_daqp)
    assert res.status == "relaxed" and res.slack > 0.1 and res.lam is None


def test_failed_warm_start_is_retried_cold_before_relaxing(setup):
    lay, qp = condensed(setup)
    hard = solve_daqp(qp)
    calls = []

    def cold(q):
        calls.append(q)
        return solve_daqp(q)

    for status in ("optimal_inexact", "cycling", "iteration_limit", "infeasible"):
        calls.clear()
        res = solve_relaxed(qp, lay.groups, QPSolution(hard.z + 1, status, 7, warm_started=True), cold)
        assert res.status == "optimal" and calls == [qp] and res.iterations == 7 + hard.iterations
        np.testing.assert_array_equal(res.lam, hard.lam)
    calls.clear()        # a cold failure is not repeated: straight to the relaxation
    res = solve_relaxed(qp, lay.groups, QPSolution(hard.z, "infeasible"), cold)
    assert res.status == "relaxed" and len(calls) == 1 and calls[0] is not qp


def test_inexact_solution_accepted_only_when_nearly_feasible(setup):
    lay, qp = condensed(setup)
    hard = solve_daqp(qp)
    res = solve_relaxed(qp, lay.groups, QPSolution(hard.z, "optimal_inexact"), solve_daqp)
    assert res.status == "optimal" and res.solution.status == "optimal_inexact"
    res = solve_relaxed(qp, lay.groups, QPSolution(hard.z + 10.0, "optimal_inexact"), solve_daqp)
    assert res.status == "relaxed" and res.slack < 1e-8          # exact penalty: the hard solution
    np.testing.assert_allclose(res.z, hard.z, atol=1e-6)


@pytest.mark.parametrize("psi", [np.deg2rad(-70), 3.0, 1e3, 1e7])
def test_relaxation_penalty_stays_exact_for_a_far_reference(setup, psi):
    """A feasible QP relaxed keeps its solution however large its linear term (1e9 at psi = 1e7)."""
    m = setup[0]
    x, u = m.equilibrium(np.deg2rad(-80))
    lin = linearize(m, x, u)
    r = np.column_stack([np.full(N_P, psi), np.zeros(N_P)])
    lay, qp = condensed((m, x, u, *discretize(lin.A_c, lin.B_c, lin.K, 0.01), r))
    hard = solve_daqp(qp)
    res = solve_relaxed(qp, lay.groups, QPSolution(np.zeros(qp.n), "infeasible"), solve_daqp)
    assert hard.ok and res.status == "relaxed" and res.slack < 1e-8 and qp.max_violation(res.z) < 1e-6
    assert qp.objective(res.z) == pytest.approx(qp.objective(hard.z), rel=1e-9, abs=1e-9)
    assert relaxation_weights(qp)[0] >= 1e4 * penalty_scale(qp) >= np.abs(qp.f).max()


def test_cvxpy_statuses_are_mapped_and_a_bad_hessian_is_a_status():
    assert not QPSolution(np.zeros(1), CVXPY_STATUS["optimal_inaccurate"]).ok
    infeasible = DenseQP(np.eye(1), np.zeros(1), np.vstack([np.eye(1), np.eye(1)]), np.array([1.0, -3.0]),
                         np.array([2.0, -2.0]))
    assert CvxpyQP().solve(infeasible).status in ("infeasible", "infeasible_inexact")
    nonpd = DenseQP(np.array([[1.0, 2.0], [2.0, 1.0]]), np.zeros(2), np.eye(2), -np.ones(2), np.ones(2))
    sol = CvxpyQP().solve(nonpd)
    assert "positive definite" in sol.status and not sol.ok


def test_a_dense_qp_too_large_for_memory_is_refused_before_it_is_built(setup):
    m = setup[0]
    with pytest.raises(ValueError, match="horizon=3000: the dense QP would need more than 4 GiB"):
        QPLayout(3000, Q, R, m.state_constraints, m.u_lower, m.u_upper)
    lay = QPLayout(2000, Q, R, m.state_constraints, m.u_lower, m.u_upper, blocks=(1, 2, 4, 8, 1985))
    assert lay.T.shape == (6000, 15)
