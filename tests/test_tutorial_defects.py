"""Tests of vsa.lab.tutorial_defects: each defect against an explicit computation, and its effect."""
import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from vsa.core.discretize import discretize
from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel
from vsa.core.prediction import delta_matrix, prediction_matrices, rollout
from vsa.core.slmpc import SLMPC
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import SimResult, simulate
from vsa.lab.tutorial_defects import (
    ENVELOPE,
    VARIANTS,
    TutorialDefectsSLMPC,
    defect_summary,
    envelope_exit,
    horizon_predictions,
    late_affine_shift,
    predict_states,
    run_variants,
)


@pytest.fixture(autouse=True)
def one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(scope="module")
def model():
    return VSAModel()


@pytest.fixture(scope="module")
def moving_state(model):
    """A state in motion (the link accelerating after a step), the previous one and the input."""
    x0, u0 = model.initial_state()
    u = u0 + np.array([0.6, 0.3, -0.4])
    xs = [x0]
    for _ in range(8):
        xs.append(rk4_step(model.f, xs[-1], u, 0.01, 2))
    return xs[-1], xs[-2], u


def ref_window(psi_deg=-70.0, n=20):
    return np.column_stack([np.full(n, np.deg2rad(psi_deg)), np.zeros(n)])


def defective_loop(A, B, K, x, u_seq):
    """The tutorial's prediction written as a loop: the first step has no affine term."""
    out = [np.asarray(x, float)]
    for i, u in enumerate(u_seq):
        out.append(A @ out[-1] + B @ u + (K if i >= 1 else 0.0))
    return np.array(out)


def test_late_affine_shift_and_predict_states_against_explicit_loops():
    rng = np.random.default_rng(3)
    A, B = np.eye(4) + 0.05 * rng.standard_normal((4, 4)), rng.standard_normal((4, 2))
    K, x, U = rng.standard_normal(4), rng.standard_normal(4), rng.standard_normal((7, 2))
    s = late_affine_shift(A, K, 7)
    assert np.all(s[0] == 0.0)
    for i in range(1, 8):
        np.testing.assert_allclose(s[i], np.linalg.matrix_power(A, i - 1) @ K, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(predict_states(A, B, K, x, U), rollout(A, B, K, x, U), atol=1e-12)
    late = predict_states(A, B, K, x, U, late_affine=True)
    np.testing.assert_allclose(late, defective_loop(A, B, K, x, U), atol=1e-12)
    np.testing.assert_allclose(rollout(A, B, K, x, U) - late, s, atol=1e-12)


def test_late_affine_qp_is_the_qp_of_the_defective_prediction(model, moving_state):
    """The δu-QP written out from calc_hp's prediction: the same Hessian and rows as the correct QP,
    the linear term and the state-row bounds of the defective free response."""
    x, _, u_prev = moving_state
    n_p, n_u = 20, model.n_u
    c = TutorialDefectsSLMPC(model, late_affine=True, stale_derivative=False)
    A_d, B_d, K_d = c.discretize_model(*c.linearize_at(x, u_prev))
    r = ref_window()
    qp = c.condense(A_d, B_d, K_d, x, u_prev, r)
    good = SLMPC(model).condense(A_d, B_d, K_d, x, u_prev, r)
    np.testing.assert_array_equal(qp.H, good.H)
    np.testing.assert_array_equal(qp.A, good.A)
    xf = defective_loop(A_d, B_d, K_d, x, np.tile(u_prev, (n_p, 1)))       # the free response, u held
    HD = prediction_matrices(A_d, B_d, model.C, model.D, n_p).H @ delta_matrix(n_p, n_u)
    q = np.tile([100.0, 0.1], n_p)
    np.testing.assert_allclose(qp.f, HD.T @ (q * (xf[:n_p] @ model.C.T - r).reshape(-1)), rtol=1e-9, atol=1e-9)
    rows = model.state_constraints
    span = rows.upper - rows.lower
    v_free = (rows.values(xf[1:]) / span).reshape(-1)
    st = qp.blocks["state"]
    np.testing.assert_allclose(qp.lower[st], np.tile(rows.lower / span, n_p) - v_free, atol=1e-12)
    np.testing.assert_allclose(qp.upper[st], np.tile(rows.upper / span, n_p) - v_free, atol=1e-12)
    assert np.max(np.abs(good.f - qp.f)) > 1e-3


def test_stale_derivative_uses_the_previous_state(model, moving_state):
    x, x_prev, u_prev = moving_state
    c = TutorialDefectsSLMPC(model, late_affine=False, stale_derivative=True)
    _, _, K0 = c.linearize_at(x_prev, u_prev)             # first call: the exact derivative
    np.testing.assert_array_equal(K0, SLMPC(model).linearize_at(x_prev, u_prev)[2])
    A_c, B_c, K = c.linearize_at(x, u_prev)
    A_ok, B_ok = model.jacobians(x, u_prev)
    np.testing.assert_array_equal(A_c, A_ok)
    np.testing.assert_array_equal(B_c, B_ok)
    np.testing.assert_allclose(A_c @ x + B_c @ u_prev + K, model.f(x_prev, u_prev), atol=1e-9)
    assert np.max(np.abs(model.f(x, u_prev) - model.f(x_prev, u_prev))) > 1.0   # a real difference
    c.reset()
    assert c.previous_state is None
    c.control(x, u_prev, ref_window())
    np.testing.assert_array_equal(c.previous_state, x)


def test_horizon_predictions_against_explicit_models(model, moving_state):
    x, x_prev, u_prev = moving_state
    mpc = SLMPC(model)
    mpc.control(x, u_prev, ref_window())
    U = mpc.plan
    pr = horizon_predictions(model, x, u_prev, U, x_prev)
    assert set(pr) == {"plant"} | set(VARIANTS)
    plant = [x]
    for u in U:
        plant.append(rk4_step(model.f, plant[-1], u, 0.01, 2))
    np.testing.assert_allclose(pr["plant"], np.array(plant), atol=1e-12)
    A_c, B_c = model.jacobians(x, u_prev)
    good = discretize(A_c, B_c, model.f(x, u_prev) - A_c @ x - B_c @ u_prev, 0.01)
    stale = discretize(A_c, B_c, model.f(x_prev, u_prev) - A_c @ x - B_c @ u_prev, 0.01)
    np.testing.assert_allclose(pr["correct"], rollout(*good, x, U), atol=1e-10)
    np.testing.assert_allclose(pr["late affine"], defective_loop(*good, x, U), atol=1e-10)
    np.testing.assert_allclose(pr["stale derivative"], rollout(*stale, x, U), atol=1e-10)
    np.testing.assert_allclose(pr["both defects"], defective_loop(*stale, x, U), atol=1e-10)


@pytest.fixture(scope="module")
def runs(model):
    """The four variants on the first 1.6 s, cut where they leave the envelope; the late affine one, uncut."""
    ref = paper_reference(duration=1.6)
    return (run_variants(model, ref, {"late affine": (True, False)}, stop_outside_envelope=False),
            run_variants(model, ref))


def test_both_flags_off_is_slmpc_exactly(model, runs):
    a = simulate(SLMPC(model), model, paper_reference(duration=1.6))
    np.testing.assert_array_equal(runs[1]["correct"].u, a.u)
    assert runs[1]["correct"].meta["controller"] == "SLMPC"
    assert runs[1]["both defects"].meta["controller"] == "SLMPC (late affine, stale derivative)"


def test_closed_loop_summary_is_what_the_runs_give(model, runs):
    """RMSE, violation and statuses recomputed from the states; a run that left the envelope is cut there."""
    full, cut = runs
    summ = defect_summary(cut, model)
    rows = model.state_constraints
    for name, r in cut.items():
        err = np.rad2deg(r.x[:, 0] - r.r[:, 0])
        ex = summ[name]["envelope_exit"]
        if ex is None:
            assert summ[name]["rmse_deg"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
            assert r.t.size == 161
        else:
            assert np.isnan(summ[name]["rmse_deg"]) and r.t.size == ex["k"] + 1 == r.u.shape[0]
            assert r.meta["envelope_exit"] == ex and all(v.size == r.t.size for v in r.stage_times.values())
            if name in full:
                np.testing.assert_array_equal(r.x, full[name].x[:r.t.size])
        v = np.maximum(rows.lower - r.x @ rows.V.T - rows.c, r.x @ rows.V.T + rows.c - rows.upper)
        assert summ[name]["max_violation"] == pytest.approx((np.maximum(v, 0.0) / (rows.upper - rows.lower)).max(),
                                                            abs=1e-15)
        assert sum(summ[name]["status"].values()) == r.t.size
    lost = np.flatnonzero(np.rad2deg(np.abs(full["late affine"].x[:, 0] - full["late affine"].r[:, 0])) > 90.0)
    assert lost.size and summ["late affine"]["envelope_exit"]["k"] == lost[0]
    assert summ["late affine"]["envelope_exit"]["reason"].startswith("link lost")
    assert summ["correct"]["envelope_exit"] is None


def _compressions(model, x):
    """delta1, delta2 (m) from the paper's formulas (Sec. III-A), independent of the model's rows."""
    p = model.params
    return np.column_stack([p.delta0 - p.rho * (x[:, 0] + np.pi / 2) + p.rho_p * (x[:, 3] - p.theta1_0),
                            p.delta0 + p.rho * (x[:, 0] + np.pi / 2) - p.rho_p * (x[:, 4] - p.theta2_0)])


def test_envelope_exit_finds_the_first_sample_outside(model, runs):
    ok = runs[1]["correct"]
    assert envelope_exit(ok, model) is None
    upper = model.constraints.compression[1]
    x = ok.x.copy()
    x[30:, 0] = ok.r[30:, 0] + np.deg2rad(91.0)                       # the link lost at sample 30
    run = SimResult(t=ok.t, x=x, u=ok.u, y=x[:, :2], r=ok.r, compute_time=ok.compute_time, status=ok.status)
    out = envelope_exit(run, model)
    assert out["k"] == 30 and out["t"] == pytest.approx(0.3) and out["reason"].startswith("link lost")
    np.testing.assert_allclose(out["compression_mm"], 1e3 * _compressions(model, x)[30], atol=1e-9)
    x2 = x.copy()                                                     # spring 1 at 2.2 x its bound from 20
    x2[20:, 3] += (2.2 * upper - _compressions(model, x)[20:, 0]) / model.params.rho_p
    run2 = SimResult(t=ok.t, x=x2, u=ok.u, y=x2[:, :2], r=ok.r, compute_time=ok.compute_time, status=ok.status)
    out2 = envelope_exit(run2, model)
    assert out2["k"] == 20 and "spring 1 beyond its travel" in out2["reason"]
    assert out2["compression_mm"][0] == pytest.approx(2.2e3 * upper, rel=1e-9)
    assert envelope_exit(run2, model, max_link_error_deg=120.0, compression_factor=3.0) is None
    assert ENVELOPE == {"max_link_error_deg": 90.0, "compression_factor": 2.0}
    with pytest.raises(ValueError, match="compression_factor"):
        envelope_exit(ok, model, compression_factor=float("nan"))
