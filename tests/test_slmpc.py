"""vsa.core.slmpc: one SLMPC step and its closed loop, against a second solver and the plant."""
import numpy as np
import pytest

import vsa.core.slmpc as slmpc_mod
from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel
from vsa.core.qp import QPSolution
from vsa.core.slmpc import SLMPC, growing_blocks
from vsa.lab.metrics import rmse_deg
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate


@pytest.fixture(scope="module")
def model():
    return VSAModel()


def ref_window(psi_deg=-70.0, n=20):
    return np.column_stack([np.full(n, np.deg2rad(psi_deg)), np.zeros(n)])


def test_daqp_and_cvxpy_controllers_agree(model):
    x0, u0 = model.initial_state()
    a, b = SLMPC(model), SLMPC(model, solver="cvxpy")
    np.testing.assert_allclose(a.control(x0, u0, ref_window()), b.control(x0, u0, ref_window()), atol=1e-6)
    assert a.diagnostics.objective == pytest.approx(b.diagnostics.objective, rel=1e-6)


def test_the_step_applies_the_first_input_of_the_plan_and_reports_its_stages(model):
    x0, u0 = model.initial_state()
    mpc = SLMPC(model)
    u = mpc.control(x0, u0, ref_window())
    np.testing.assert_array_equal(u, mpc.plan[0])
    d = mpc.diagnostics
    assert d.status == "optimal" and d.iterations > 0 and mpc.backend == "numpy"
    assert set(d.times) == {"linearize", "discretize", "condense", "solve", "total"}
    assert d.times["total"] >= sum(d.times[k] for k in ("linearize", "discretize", "condense", "solve"))
    # the plan is the QP's solution: u^k = u^{k-1} + du^k ...
    z = np.linalg.lstsq(mpc.layout.T, (mpc.plan - u0).ravel(), rcond=None)[0]
    assert d.objective == pytest.approx(mpc.last_qp.objective(z), rel=1e-9)


@pytest.mark.parametrize("kwargs, message", [
    (dict(Ts=0.0), "Ts must be a positive finite number (s)"), (dict(horizon=1), "horizon must be an int >= 2"),
    (dict(horizon=2.5), "horizon must be an int"), (dict(Q=(1.0,)), "Q must have shape (2,)"),
    (dict(Q=(-1.0, 1.0)), "Q entries must be >= 0"), (dict(R=(1e-3, 0.0, 1e-1)), "R entries must be > 0"),
    (dict(Q=(1e30, 1.0)), "Q entries must be >= 0 and <= 1e+12"), (dict(solver="qpoases"), "solver must be one of"),
    (dict(input_weight="paper"), "input_weight must be one of"), (dict(soft_weight="x"), "soft_weight"),
    (dict(blocks=(5, 5)), "blocks must sum to horizon=20"), (dict(blocks=30), "blocks must be in 1..horizon=20"),
    (dict(warm_start=1), "warm_start must be True or False"), (dict(cost="paper"), "unknown option(s) 'cost'"),
])
def test_bad_settings_are_refused_in_one_line_naming_the_option(model, kwargs, message):
    with pytest.raises(ValueError) as exc:
        SLMPC(model, **kwargs)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_call_arguments_name_the_argument(model):
    mpc, (x0, u0), r = SLMPC(model), model.initial_state(), ref_window()
    for args, name in [((x0[:6], u0, r), "x"), ((np.r_[x0[:6], np.nan], u0, r), "x"), ((x0, u0[:2], r), "u_prev"),
                       ((x0, [np.inf, 0, 0], r), "u_prev"), ((x0, u0, r[:5]), "r"), ((x0, u0, "r"), "r")]:
        with pytest.raises(ValueError, match=f"^{name} must"):
            mpc.control(*args)


def test_a_recoverable_violation_is_solved_hard(model):
    """Motor 1 at 9 rad/s: the current can brake it below 5 rad/s within one sample."""
    x, u0 = model.initial_state()
    x[5] = 9.0
    mpc = SLMPC(model)
    u = mpc.control(x, u0, ref_window())
    assert mpc.diagnostics.status == "optimal" and rk4_step(model.f, x, u, 0.01, 2)[5] <= 5.0 + 1e-3


@pytest.mark.parametrize("index, value, row", [(5, 60.0, "dtheta1"), (3, 0.13636 + 0.036 / 0.022, "delta1")])
def test_infeasible_start_is_answered_safely(model, index, value, row):
    """Motor 1 at 60 rad/s, or spring 1 at 39 mm (> 35 mm): no input restores the bound by the next
    sample (the current changes the motor speed by at most K_m I_max Ts / J_m = 21.7 rad/s)."""
    x, u0 = model.initial_state()
    x[index] = value
    mpc = SLMPC(model)
    u = mpc.control(x, u0, ref_window())
    assert mpc.diagnostics.status == "violating" and mpc.diagnostics.slack > 1e-2
    assert np.all(u >= model.u_lower) and np.all(u <= model.u_upper)
    rows = model.state_constraints
    j = rows.names.index(row)
    assert rows.violation(rk4_step(model.f, x, u, 0.01, 2))[j] < rows.violation(x)[j]


def test_solver_failure_falls_back_to_the_shifted_plan(model, monkeypatch):
    x0, u0 = model.initial_state()
    mpc = SLMPC(model)
    mpc.control(x0, u0, ref_window())
    plan = mpc.plan.copy()
    monkeypatch.setattr(slmpc_mod, "solve_daqp", lambda qp, sense=None: QPSolution(np.full(qp.n, np.nan), "cycling"))
    u = mpc.control(x0, u0, ref_window())
    assert mpc.diagnostics.status == "fallback" and np.isnan(mpc.diagnostics.objective)
    np.testing.assert_array_equal(u, plan[1])


def test_weighting_the_inputs_leaves_a_steady_state_error_and_the_increments_do_not(model):
    """Sec. II-C's stated purpose of the δu form, which needs R on the increments (chapter 9)."""
    ref = paper_reference().truncated(2.95)       # hold at -70 deg from t = 1 s
    errs = {}
    for weight in ("increment", "absolute"):
        res = simulate(SLMPC(model, input_weight=weight), model, ref)
        errs[weight] = np.abs(np.rad2deg(res.x[-20:, 0] - res.r[-20:, 0])).max()
    assert errs["increment"] < 1e-6 and errs["absolute"] > 1e-3


def test_move_blocking_tracks_like_the_dense_controller(model):
    ref = paper_reference(duration=1.5)
    dense = rmse_deg(simulate(SLMPC(model), model, ref))
    blocked = SLMPC(model, blocks=5)
    assert blocked.settings.blocks == tuple(growing_blocks(20, 5)) == (1, 2, 3, 5, 9)
    assert abs(rmse_deg(simulate(blocked, model, ref)) - dense) < 0.1 * dense
    assert growing_blocks(100, 10)[0] == 1 and sum(growing_blocks(100, 10)) == 100
