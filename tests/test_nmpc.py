"""vsa.core.nmpc: IPOPT's converged NMPC against the RTI iterated to convergence, and its safeguards."""
import numpy as np
import pytest

from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel
from vsa.core.nmpc import NMPC
from vsa.core.rti import RTI

N = 20


@pytest.fixture(scope="module")
def model():
    return VSAModel()


@pytest.fixture(scope="module")
def ipopt(model):
    return NMPC(model)


@pytest.mark.parametrize("psi_ref_deg, input_weight", [(-70.0, "absolute"), (-88.0, "absolute"),
                                                      (-70.0, "increment")])
def test_rti_iterated_to_convergence_equals_ipopt(model, ipopt, psi_ref_deg, input_weight):
    """On either cost: R on the inputs (the paper's NMPC), or on their increments (SLMPC's)."""
    x0, u0 = model.initial_state()
    x0 = x0 + np.array([0.02, 0.1, 0.0, 0.0, 0.0, 0.5, -0.3])
    r = np.tile([np.deg2rad(psi_ref_deg), 0.0], (N, 1))
    ipopt.reset()
    if input_weight == "increment":
        ipopt = NMPC(model, input_weight="increment", Q=(100.0, 0.1), R=(1e-3, 1e-3, 1e-1))
    same = dict(input_weight=ipopt.settings.input_weight, Q=ipopt.settings.Q, R=ipopt.settings.R)
    rti = RTI(model, **same)
    u_ip, u_rti = ipopt.control(x0, u0, r), rti.solve_to_convergence(x0, u0, r)
    assert ipopt.diagnostics.status == rti.diagnostics.status == "optimal" and 1 < rti.diagnostics.sqp_iterations < 100
    scale = np.abs(u_ip).max()
    assert np.abs(u_rti - u_ip).max() < 1e-5 * scale and np.abs(rti.plan - ipopt.plan).max() < 1e-4 * scale
    assert rti.diagnostics.objective == pytest.approx(ipopt.diagnostics.objective, rel=1e-7)
    one = RTI(model, **same)           # a single step from the held input is not converged (teeth)
    one.control(x0, u0, r)
    assert np.abs(one.plan - ipopt.plan).max() > 1e-3 * scale


@pytest.mark.parametrize("cls", [NMPC, RTI])
def test_infeasible_start_is_relaxed_with_one_meaning_of_slack(model, ipopt, cls):
    c = ipopt if cls is NMPC else RTI(model)
    x, u0 = model.initial_state()
    r = np.tile([-np.pi / 2, 0.0], (N, 1))
    x[5] = 9.0                              # outside |dtheta| <= 5, but brakable within one sample
    c.reset()
    c.control(x, u0, r)
    assert c.diagnostics.status == "optimal" and c.diagnostics.x_violation == pytest.approx(0.4)
    x[5] = 40.0                             # not brakable to 5 rad/s in 10 ms (~22 rad/s per sample)
    c.reset()
    u = c.control(x, u0, r)
    d = c.diagnostics
    assert d.status == "violating" and u[0] == pytest.approx(model.u_lower[0])       # full braking
    rows = model.state_constraints
    worst = rows.violation(c.trajectory[0][1:]) / (rows.upper - rows.lower)
    assert d.slack == pytest.approx(worst.max(), rel=1e-5)
    assert np.argmax(worst.max(axis=0)) == rows.names.index("dtheta1")
    c.reset()


def test_ipopt_failure_falls_back_to_the_held_input(model):
    x0, u0 = model.initial_state()
    c = NMPC(model, max_iter=1)
    u = c.control(x0, u0, np.tile([np.deg2rad(-70.0), 0.0], (N, 1)))
    assert c.diagnostics.status == "fallback" and np.isnan(c.diagnostics.objective)
    np.testing.assert_array_equal(u, np.clip(u0, model.u_lower, model.u_upper))


def test_ipopt_options_reach_ipopt(model):
    x0, u0 = model.initial_state()
    x = x0 + np.array([0.02, 0.1, 0.0, 0.0, 0.0, 0.5, -0.3])
    r = np.tile([np.deg2rad(-70.0), 0.0], (N, 1))
    a, b = NMPC(model, obj_scaling=1.0), NMPC(model, ipopt_options={"obj_scaling_factor": 1.0})
    ua = a.control(x, u0, r)
    np.testing.assert_array_equal(ua, b.control(x, u0, r))
    assert not np.array_equal(ua, NMPC(model).control(x, u0, r))
    with pytest.raises(ValueError, match="unknown option"):
        RTI(model, ipopt_options={"tol": 1.0})


def test_relaxation_weight_is_the_rule_of_every_controller(model, ipopt):
    x0, u0 = model.initial_state()
    r = np.tile([np.deg2rad(-70.0), 0.0], (N, 1))
    ipopt.reset()
    ipopt.control(x0, u0, r)
    qp, _, _ = ipopt.condense(*ipopt.linearize(), x0, r)
    h = np.abs(np.diag(qp.H)).max()
    assert ipopt.relaxation_weight(x0, r) == pytest.approx(1e4 * max(1 + h + np.abs(qp.f).max(), 1 + h))
    assert NMPC(model, soft_weight=5.0).relaxation_weight(x0, r) == 5.0
    ipopt.reset()


def test_disturbance_and_output_offset(model, ipopt):
    """The disturbance is a parameter of one NLP built once; an output offset d is tracking r - d."""
    x0, u0 = model.initial_state()
    r = np.tile([np.deg2rad(-80.0), 0.0], (N, 1))
    d = np.array([np.deg2rad(0.5), 0.01])
    a, b = NMPC(model), ipopt
    b.reset()
    a.output_disturbance = d
    x = x0
    for _ in range(2):
        ua = a.control(x, u0, r)
        np.testing.assert_array_equal(ua, b.control(x, u0, r - d))
        X, U = a.trajectory
        e = X[:-1] @ model.C.T + d - r
        assert a.diagnostics.objective == pytest.approx(np.sum(e**2 * a.Q) + np.sum(U**2 * a.R), rel=1e-9)
        x = rk4_step(model.f, x, ua, 0.01, 2)
    a.disturbance = np.zeros(7)
    a.control(x, u0, r)
    built = a._nlps[True]
    a.disturbance = np.ones(7) * 1e-3
    a.control(x, u0, r)
    assert a._nlps[True] is built and a.diagnostics.status == "optimal"
    b.reset()
