"""vsa.fast.structured: HPIPM on the stage-wise QP against DAQP on the dense one (the same QP)."""
import tracemalloc

import numpy as np
import pytest

from vsa.core.model import VSAModel
from vsa.core.qp import penalty_scale, solve_daqp
from vsa.core.slmpc import SLMPC
from vsa.fast import structured
from vsa.fast.structured import StructuredSLMPC
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate


@pytest.fixture(scope="module")
def model():
    return VSAModel()


def states(m):
    """Operating points off equilibrium (velocities, a spring preload): constraints active."""
    out = []
    for psi, dx in ((-80, [0.03, 0.2, 5.0, 0.01, -0.01, 0.5, -0.3]), (-90, [0.0] * 7),
                    (-100, [0.02, 0.3, 1.0, -0.05, 0.05, 0.3, 0.3])):
        x, u = m.equilibrium(np.deg2rad(psi))
        out.append((x + np.array(dx), u))
    return out


def step(x, n_p):
    """A 20 deg step of the link from where it is."""
    return np.column_stack([np.full(n_p, x[0] + np.deg2rad(20)), np.zeros(n_p)])


def assert_same_step(sparse, dense, plan_tol=1e-5):
    """Interior point (HPIPM) against active set (DAQP): the applied input and the objective to round-off.

    The plan's late increments reach the cost only through the small R: they agree to HPIPM's accuracy.
    """
    a, b = sparse.diagnostics, dense.diagnostics
    assert a.status == b.status
    np.testing.assert_allclose(sparse.plan[0], dense.plan[0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(sparse.plan, dense.plan, rtol=0, atol=plan_tol)
    assert a.objective == pytest.approx(b.objective, rel=1e-8)
    assert a.slack == pytest.approx(b.slack, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("input_weight", ["increment", "absolute"])
def test_hpipm_equals_daqp_on_the_hard_qp(model, input_weight):
    sparse = StructuredSLMPC(model, input_weight=input_weight)
    dense = SLMPC(model, input_weight=input_weight, warm_start=False)
    for x, u in states(model):
        r = step(x, 20)
        sparse.control(x, u, r), dense.control(x, u, r)
        assert np.count_nonzero(solve_daqp(dense.last_qp).lam) > 0        # constraints active
        assert sparse.diagnostics.status == "optimal" and sparse.diagnostics.qp_status == "optimal"
        assert_same_step(sparse, dense)


def test_repeated_solves_on_one_controller_equal_fresh_ones(model):
    """CasADi 3.8.2's re-used FunctionBuffer of the HPIPM conic gave wrong solutions from the 2nd call."""
    sparse = StructuredSLMPC(model, horizon=15)
    pts = states(model)
    first = [sparse.control(x, u, step(x, 15)) for x, u in pts]
    again = [sparse.control(x, u, step(x, 15)) for x, u in reversed(pts)][::-1]
    fresh = [StructuredSLMPC(model, horizon=15).control(x, u, step(x, 15)) for x, u in pts]
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh)


def test_relaxation_of_an_infeasible_qp_equals_the_dense_one(model):
    """Motor 1 too fast to brake within its bound: both relax, with the same weights, to the same plan."""
    x, u = states(model)[0]
    x[5] = 60.0
    r = step(x, 20)
    sparse, dense = StructuredSLMPC(model), SLMPC(model, warm_start=False)
    sparse.control(x, u, r), dense.control(x, u, r)
    assert dense.diagnostics.status in ("relaxed", "violating") and dense.diagnostics.slack > 0
    assert sparse.diagnostics.qp_status == "optimal"
    assert_same_step(sparse, dense, plan_tol=1e-4)
    # the relaxation's weights come from the dense QP's scales, computed in stage form
    A_c, B_c, K = sparse.linearize_at(x, u)
    h, f = sparse.stages(*sparse.discretize_model(A_c, B_c, K), x, u, r).dense_scales()
    qp = dense.last_qp
    assert h == pytest.approx(np.max(np.abs(np.diag(qp.H))), rel=1e-10)
    assert 1 + h + f == pytest.approx(penalty_scale(qp), rel=1e-10)


@pytest.mark.parametrize("name, value", [("disturbance", np.linspace(-2.0, 2.0, 7)),
                                         ("output_disturbance", np.array([0.02, -0.1]))])
def test_disturbances_are_predicted_like_the_dense_slmpc(model, name, value):
    x, u = states(model)[2]
    sparse, dense = StructuredSLMPC(model), SLMPC(model, warm_start=False)
    setattr(sparse, name, value), setattr(dense, name, value)
    sparse.control(x, u, step(x, 20)), dense.control(x, u, step(x, 20))
    assert_same_step(sparse, dense)


def test_closed_loop_agrees_with_the_dense_slmpc(model):
    """HPIPM's tolerance (~1e-11 on the residuals) leaves weakly active rows ~1e-5 A off: the loops agree to 1e-3 A."""
    ref = paper_reference(duration=0.6)
    a = simulate(StructuredSLMPC(model), model, ref, progress=False)
    b = simulate(SLMPC(model), model, ref, progress=False)
    np.testing.assert_allclose(a.u[0], b.u[0], rtol=0, atol=1e-5)          # at rest: a flat cost
    assert np.abs(a.u - b.u).max() < 1e-3 and a.status.tolist() == b.status.tolist()
    assert set(a.stage_times) == {"linearize", "discretize", "stages", "solve", "total"}


def peak_memory(model, n_p: int) -> tuple[int, StructuredSLMPC]:
    """The largest memory numpy and Python took (bytes) to construct a StructuredSLMPC and solve one step."""
    tracemalloc.start()
    mpc = StructuredSLMPC(model, Ts=0.002, horizon=n_p)
    x0, u0 = model.initial_state()
    mpc.control(x0, u0, step(x0, n_p))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert mpc.diagnostics.status == "optimal" and "layout" not in vars(mpc)      # no dense QP
    return peak, mpc


def test_long_horizon_memory_grows_linearly(model):
    """The old code built the dense QP first (81 s and 2 GB at n_p = 2000); here memory is O(n_p)."""
    small, large = peak_memory(model, 100)[0], peak_memory(model, 300)[0]
    assert large < 4 * small                         # O(n_p^2) would be 9 times


def test_hpipm_equals_daqp_at_n_p_100(model):
    x, u = states(model)[0]
    sparse, dense = StructuredSLMPC(model, Ts=0.002, horizon=100), SLMPC(model, Ts=0.002, horizon=100, warm_start=False)
    sparse.control(x, u, step(x, 100)), dense.control(x, u, step(x, 100))
    assert_same_step(sparse, dense, plan_tol=5e-5)


@pytest.mark.slow
def test_horizon_2000_constructs_and_solves_without_dense_matrices(model):
    """The bug report's case. (CasADi's HPIPM interface builds its block pattern in O(n_p^2): ~20 s.)"""
    n_p = 2000
    peak, mpc = peak_memory(model, n_p)
    assert peak < 8 * (n_p * model.n_u) ** 2         # less than one dense (n_p n_u)^2 matrix


def test_fallback_when_hpipm_fails(model, monkeypatch):
    monkeypatch.setitem(structured.HPIPM_OPTIONS, "iter_max", 1)
    mpc = StructuredSLMPC(model)
    x, u = states(model)[0]
    mpc.control(x, u, step(x, 20))
    d = mpc.diagnostics
    assert (d.status, d.qp_status, d.iterations) == ("fallback", "iteration_limit", 2) and np.isnan(d.objective)
    np.testing.assert_array_equal(mpc.plan, np.tile(np.clip(u, model.u_lower, model.u_upper), (20, 1)))


def test_blocks_and_cvxpy_are_refused(model):
    with pytest.raises(ValueError, match="blocks"):
        StructuredSLMPC(model, blocks=5)
    with pytest.raises(ValueError, match="solver"):
        StructuredSLMPC(model, solver="cvxpy")
