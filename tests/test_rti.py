"""vsa.core.rti: the real-time iteration, its QP through the shared layout, its two phases."""
import numpy as np
import pytest

import vsa.core.rti as rti_module
from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel
from vsa.core.prediction import StatePrediction, trajectory_prediction
from vsa.core.qp import QPLayout, QPSolution
from vsa.core.rti import PAPER_RTI, RTI
from vsa.lab.reference import Reference, paper_reference
from vsa.lab.simulate import simulate

N = 20


@pytest.fixture(scope="module")
def model():
    return VSAModel()


@pytest.fixture()
def moved(model):
    """An RTI a few samples into a step to -70 deg, and a state a little off its predicted trajectory."""
    x0, u0 = model.initial_state()
    r = np.tile([np.deg2rad(-70.0), 0.0], (N, 1))
    c = RTI(model)
    x = x0
    for _ in range(3):
        c.control(x, u0, r)
        x = c.trajectory[0][1]
    return c, c.trajectory[0][0] + np.array([0.002, 0.01, 0.5, 0.001, -0.001, 0.05, -0.05]), r


def phi(model, c, w=0.0):
    return lambda x, u: rk4_step(lambda a, b: model.f(a, b) + w, x, u, c.Ts, c.settings.integrator_substeps)


@pytest.mark.parametrize("input_weight", ["absolute", "increment"])
def test_the_qp_is_the_shared_layout_and_half_the_change_of_the_cost(model, moved, input_weight):
    c, x, r = moved
    if input_weight == "increment":          # the same trajectory, R on the increments (SLMPC's cost)
        other = RTI(model, input_weight="increment")
        other._X, other._U, other._u_prev = c._X.copy(), c._U.copy(), np.array([0.3, -0.2, 0.1])
        c = other
    X, U = c.trajectory
    A, B, d = c.linearize()
    assert np.abs(d).max() > 1e-8                       # a trajectory with shooting gaps
    qp, Gam, xi = c.condense(A, B, d, x, r)
    dev = trajectory_prediction(A, B, d, x - X[0])
    lay = QPLayout(N, PAPER_RTI.Q, PAPER_RTI.R, model.state_constraints, model.u_lower, model.u_upper,
                   variables="absolute", input_weight=input_weight)
    ref = lay.condense(StatePrediction(x_free=X + dev.x_free, Gamma=dev.Gamma), U, r, model.C, model.D, c._u_prev)
    for name in ("H", "f", "A", "lower", "upper"):
        np.testing.assert_array_equal(getattr(qp, name), getattr(ref, name), err_msg=name)
    du = np.random.default_rng(5).uniform(-0.3, 0.3, size=(N, 3))
    X1 = [x]                                          # the stage models rolled out explicitly
    for i in range(N):
        X1.append(X[i + 1] + A[i] @ (X1[-1] - X[i]) + B[i] @ du[i] + d[i])
    np.testing.assert_allclose(np.array(X1), X + xi + Gam @ du.ravel(), rtol=1e-12, atol=1e-11)
    dJ = c.cost(np.array(X1), U + du, r) - c.cost(X + xi, U, r)
    assert qp.objective(du.ravel()) == pytest.approx(0.5 * dJ, rel=1e-9)


@pytest.mark.parametrize("substeps", [1, 2])
def test_stage_jacobians_and_gaps_are_phi_along_the_trajectory(model, substeps):
    """Finite differences of the plant's RK4 (with one substep some entries are structural zeros:
    the buffers must hold every entry, a regression)."""
    c = RTI(model, integrator_substeps=substeps)
    x0, u0 = model.initial_state()
    c.control(x0, u0, np.tile([np.deg2rad(-70.0), 0.0], (N, 1)))
    w = np.array([0.0, 2.0, -3.0, 0.0, 0.0, 0.5, -0.5])
    c.disturbance = w
    X, U = c.trajectory
    A, B, d = c.linearize()
    f, eps = phi(model, c, w), 1e-6
    for i in (0, 9, N - 1):
        A_fd = np.column_stack([(f(X[i] + eps * e, U[i]) - f(X[i] - eps * e, U[i])) / (2 * eps) for e in np.eye(7)])
        B_fd = np.column_stack([(f(X[i], U[i] + eps * e) - f(X[i], U[i] - eps * e)) / (2 * eps) for e in np.eye(3)])
        np.testing.assert_allclose(A[i], A_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B[i], B_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(d[i], f(X[i], U[i]) - X[i + 1], rtol=1e-12, atol=1e-12)
    P, Psi = np.eye(7), c.stage_models()[3]
    for i in range(N):
        P = A[i] @ P
        np.testing.assert_allclose(Psi[i + 1], P, rtol=1e-12, atol=1e-12 * np.abs(P).max())


def test_prepare_then_feedback_equals_one_control_and_survives_a_linearize_between(model, moved):
    c, x, r = moved
    other = RTI(model)
    other._X, other._U, other._sense = c._X.copy(), c._U.copy(), c._sense
    c.prepare(r)
    c.disturbance = np.ones(7)
    c.linearize()                                     # overwrites the buffers the prepared QP came from
    c.disturbance = None
    np.testing.assert_array_equal(c.feedback(x), other.control(x, np.zeros(3), r))
    assert set(c.diagnostics.times) >= {"prepare", "feedback", "solve", "total"}


def test_warm_started_active_set_gives_the_same_inputs(model):
    ref = paper_reference().truncated(1.3)             # the step enters the horizon at 0.8 s
    warm, cold = simulate(RTI(model), model, ref), simulate(RTI(model, warm_start=False), model, ref)
    assert set(warm.status) == set(cold.status) == {"optimal"}
    np.testing.assert_allclose(warm.u, cold.u, rtol=0, atol=1e-8)


def test_qp_failure_falls_back_to_the_shifted_plan(model, monkeypatch):
    x0, u0 = model.initial_state()
    r = np.tile([np.deg2rad(-80.0), 0.0], (N, 1))
    c = RTI(model)
    c.control(x0, u0, r)
    plan = c.plan.copy()
    failed = lambda qp, sense=None: QPSolution(np.full(qp.n, np.nan), "infeasible")    # noqa: E731
    monkeypatch.setattr(rti_module, "solve_daqp", failed)
    np.testing.assert_array_equal(c.control(x0, u0, r), plan[1])
    assert c.diagnostics.status == "fallback"
    np.testing.assert_array_equal(c.plan, np.vstack([plan[1:], plan[-1:]]))


class DisturbedVSA:
    """The VSA plant with a constant link torque (N m): ``x' = F(x, u) + w``."""

    def __init__(self, model, torque):
        p = model.params
        acc = np.linalg.solve([[p.M11, p.J1_w], [p.J1_w, p.J1_w]], [torque, 0.0])
        self.w = np.array([0.0, acc[0], acc[1], 0.0, 0.0, 0.0, 0.0])
        self.model = model

    def __getattr__(self, name):
        return getattr(self.model, name)

    def f(self, x, u):
        return self.model.f(x, u) + self.w


def test_offset_free_with_the_true_disturbance_and_the_output_offset(model):
    """0.1 N m on the link, constant reference: told w, no steady-state error; not told, a clear one."""
    plant = DisturbedVSA(model, 0.1)
    t = np.arange(300) * 0.01
    ref = Reference(t, np.column_stack([np.full(300, np.deg2rad(-80.0)), np.zeros(300)]), 0.01)
    err = {}
    class Told(RTI):                       # told the true disturbance before every call
        def control(self, x, u_prev, r):
            self.disturbance = plant.w
            return super().control(x, u_prev, r)

    for told in (False, True):
        res = simulate((Told if told else RTI)(model), plant, ref)
        err[told] = np.abs(np.rad2deg(res.x[-50:, 0] - res.r[-50:, 0]))
    assert err[True].max() < 0.05 and err[False].min() > 0.1
    # an output offset d: tracking r with d told is tracking r - d, bit for bit
    d, (x0, u0) = np.array([np.deg2rad(0.5), 0.01]), model.initial_state()
    a, b = RTI(model), RTI(model)
    a.output_disturbance = d
    r = np.tile([np.deg2rad(-80.0), 0.0], (N, 1))
    for _ in range(3):
        ua = a.control(x0, u0, r)
        np.testing.assert_array_equal(ua, b.control(x0, u0, r - d))
        x0 = rk4_step(model.f, x0, ua, 0.01, 2)
