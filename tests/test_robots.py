"""Tests of vsa.lab.robots: the arm and the no-wheel robot against textbook equations and in closed loop."""
import numpy as np
import pytest
import sympy as sp
from threadpoolctl import threadpool_limits

from vsa.core.params import Constraints, VSAParams
from vsa.core.slmpc import SLMPC
from vsa.lab.metrics import rmse_deg
from vsa.lab.reference import paper_reference
from vsa.lab.robots import ArmConstraints, ArmParams, NoWheelVSAModel, VSAArmModel, arm_reference
from vsa.lab.simulate import simulate


@pytest.fixture(autouse=True)
def one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def tensions(p, d1, d2):
    return p.alpha1 * max(d1, 0) ** 2 + p.beta1 * max(d1, 0), p.alpha2 * max(d2, 0) ** 2 + p.beta2 * max(d2, 0)


def no_wheel_by_hand(p, x, u):
    psi, dpsi, th1, th2, dth1, dth2 = x
    T1, T2 = tensions(p, p.delta0 - p.rho * (psi + np.pi / 2) + p.rho_p * (th1 - p.theta1_0),
                      p.delta0 + p.rho * (psi + np.pi / 2) - p.rho_p * (th2 - p.theta2_0))
    return np.array([dpsi, (p.rho * (T1 - T2) - p.b1_l * dpsi - p.gravity_moment * np.cos(psi)) / p.M11,
                     dth1, dth2, (p.K_m * u[0] - p.b_m * dth1 - p.rho_p * T1) / p.J_m,
                     (p.K_m * u[1] - p.b_m * dth2 + p.rho_p * T2) / p.J_m])


def fd_jacobians(m, x, u, h=1e-6):
    A = np.column_stack([(m.f(x + h * e, u) - m.f(x - h * e, u)) / (2 * h) for e in np.eye(m.n_x)])
    B = np.column_stack([(m.f(x, u + h * e) - m.f(x, u - h * e)) / (2 * h) for e in np.eye(m.n_u)])
    return A, B


def test_no_wheel_dynamics_and_jacobians():
    m = NoWheelVSAModel()
    rng = np.random.default_rng(0)
    x0, _ = m.initial_state()
    for _ in range(20):
        x, u = x0 + rng.normal(0, [0.3, 1, 0.2, 0.2, 2, 2]), rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(m.f(x, u), no_wheel_by_hand(m.params, x, u), rtol=1e-10, atol=1e-10)
        for a, b in zip(m.jacobians(x, u), fd_jacobians(m, x, u)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    heavy = m.with_params(VSAParams(m1_l=0.7, b1_l=0.01))
    assert type(heavy) is NoWheelVSAModel and heavy.params.m1_l == 0.7 and m.params.m1_l == 0.559
    np.testing.assert_allclose(heavy.f(x, u), no_wheel_by_hand(heavy.params, x, u), rtol=1e-10, atol=1e-10)


def test_no_wheel_metadata_bounds_and_initial_currents():
    m = NoWheelVSAModel()
    assert len(m.state_names) == len(m.state_units) == len(m.state_labels) == m.n_x == 6
    for e in m.encoders:
        assert m.state_names[e.angle_index] == e.name and m.state_names[e.velocity_index] == "d" + e.name
    assert m.state_constraints.names == ("dtheta1", "dtheta2", "delta1", "delta2")     # no wheel speed
    m2 = NoWheelVSAModel(constraints=Constraints(u_lower=(-1.0, -2.0, -0.5), u_upper=(1.5, 2.5, 0.5)))
    assert m2.u_lower.tolist() == [-1.0, -2.0] and m2.u_upper.tolist() == [1.5, 2.5]
    p = m.params
    x0, u0 = m.initial_state()
    T = tensions(p, p.delta0, p.delta0)
    np.testing.assert_allclose(m.tensions(x0), T, rtol=1e-12)
    np.testing.assert_allclose(u0, [p.rho_p * T[0] / p.K_m, -p.rho_p * T[1] / p.K_m], rtol=1e-12)
    np.testing.assert_allclose(m.f(x0, u0)[[0, 2, 3, 4, 5]], 0.0, atol=1e-12)


def test_slmpc_controls_the_second_robot():
    m = NoWheelVSAModel()
    ref = paper_reference(duration=2.0)
    res = simulate(SLMPC(m, R=(1e-3, 1e-3)), m, ref)
    assert rmse_deg(res) < 0.3 * np.sqrt(np.mean(np.rad2deg(ref.r[:, 0] + np.pi / 2) ** 2))
    assert np.all(res.u <= m.u_upper) and np.all(res.u >= m.u_lower)
    rows = m.state_constraints
    assert (rows.violation(res.x) / (rows.upper - rows.lower)).max() < 5e-3
    with pytest.raises(ValueError, match="R must have shape"):
        SLMPC(m)            # the default R has three entries: this robot has two inputs


# ---- the two-link arm with a VSA shoulder (chapter 13) ---------------------------------------
def arm_by_hand(p, x, u):
    """The textbook two-link arm (Spong, Hutchinson & Vidyasagar, relative elbow angle) + the tendons."""
    q1, dq1, q2, dq2, th1, th2, dth1, dth2 = x
    T1, T2 = tensions(p, p.delta0 - p.rho * (q1 + np.pi / 2) + p.rho_p * (th1 - p.theta1_0),
                      p.delta0 + p.rho * (q1 + np.pi / 2) - p.rho_p * (th2 - p.theta2_0))
    c2, s2 = np.cos(q2), np.sin(q2)
    M = np.array([[p.m1 * p.Lc1**2 + p.J1 + p.m2 * (p.L1**2 + p.Lc2**2 + 2 * p.L1 * p.Lc2 * c2) + p.J2,
                   p.m2 * (p.Lc2**2 + p.L1 * p.Lc2 * c2) + p.J2],
                  [p.m2 * (p.Lc2**2 + p.L1 * p.Lc2 * c2) + p.J2, p.m2 * p.Lc2**2 + p.J2]])
    h = p.m2 * p.L1 * p.Lc2 * s2 * np.array([-(2 * dq1 * dq2 + dq2**2), dq1**2])
    g = p.g * np.array([(p.m1 * p.Lc1 + p.m2 * p.L1) * np.cos(q1) + p.m2 * p.Lc2 * np.cos(q1 + q2),
                        p.m2 * p.Lc2 * np.cos(q1 + q2)])
    ddq = np.linalg.solve(M, np.array([p.rho * (T1 - T2) - p.b1 * dq1, p.k_e * u[2] - p.b2 * dq2]) - h - g)
    return np.array([dq1, ddq[0], dq2, ddq[1], dth1, dth2, (p.K_m * u[0] - p.b_m * dth1 - p.rho_p * T1) / p.J_m,
                     (p.K_m * u[1] - p.b_m * dth2 + p.rho_p * T2) / p.J_m])


def random_arm_states(m, rng, n=20):
    x0 = m.initial_state()[0]
    for _ in range(n):
        yield x0 + rng.normal(0, [0.6, 2, 1.0, 3, 0.2, 0.2, 3, 3]), rng.uniform(m.u_lower, m.u_upper)


def test_arm_against_the_textbook_two_link_arm():
    m = VSAArmModel()
    for x, u in random_arm_states(m, np.random.default_rng(5)):
        np.testing.assert_allclose(m.f(x, u), arm_by_hand(m.params, x, u), rtol=1e-9, atol=1e-9)
        A, B = m.jacobians(x, u)
        A_fd, B_fd = fd_jacobians(m, x, u)
        np.testing.assert_allclose(A, A_fd, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-6)
    heavy = m.with_params(ArmParams(m2=0.3))
    assert type(heavy) is VSAArmModel and heavy.params.m2 == 0.3 and m.params.m2 == 0.15
    np.testing.assert_allclose(heavy.f(x, u), arm_by_hand(heavy.params, x, u), rtol=1e-9, atol=1e-9)


def test_arm_power_balance():
    """dE/dt = motor power - friction losses, E = kinetic + gravity + spring energy (no equations typed)."""
    m = VSAArmModel()
    p, S = m.params, m.symbols
    energy = sp.lambdify(list(S["x"]), (S["kinetic"] + S["potential"]).subs(m.params_subs()))

    def E(x):
        d = np.maximum(m.compressions(x), 0.0)
        return energy(*x) + float(np.sum([p.alpha1, p.alpha2] * d**3 / 3 + [p.beta1, p.beta2] * d**2 / 2))

    rng = np.random.default_rng(8)
    for x, u in random_arm_states(m, rng, 10):
        x[4:6] = m.initial_state()[0][4:6] + rng.uniform(0, 0.3, 2) * [1, -1]   # both springs loaded
        dx, h = m.f(x, u), 1e-6
        dE = (E(x + h * dx) - E(x - h * dx)) / (2 * h)
        power = p.K_m * (u[0] * x[6] + u[1] * x[7]) + p.k_e * u[2] * x[3]
        losses = p.b1 * x[1]**2 + p.b2 * x[3]**2 + p.b_m * (x[6]**2 + x[7]**2)
        assert abs(dE - (power - losses)) < 1e-6 * (1 + abs(power) + losses)


def test_arm_equilibria_and_holding_limits():
    m = VSAArmModel()
    p = m.params
    for psi1, psi2, dmin in ((-90, 0, None), (-60, 45, None), (-110, -30, None), (-100, 0, 0.015), (-45, 0, None)):
        x, u = m.equilibrium(np.deg2rad(psi1), np.deg2rad(psi2), delta_min=dmin)
        np.testing.assert_allclose(m.f(x, u), 0.0, atol=1e-9)
        assert np.isclose(m.compressions(x).min(), p.delta0 if dmin is None else dmin)
        T1, T2 = m.tensions(x)          # the holding torques are gravity's: rho (T1 - T2) and k_e Ie
        np.testing.assert_allclose([p.rho * (T1 - T2), p.k_e * u[2]], m.gravity_torques(x[0], x[2]), atol=1e-12)
    assert np.allclose(m.joint_positions(m.initial_state()[0])[2], [0.0, -(p.L1 + p.L2)])
    assert p.gravity_moment > m.max_holding_torque()       # stretched horizontally it cannot be held
    with pytest.raises(ValueError, match="cannot hold"):
        m.equilibrium(0.0, 0.0)
    m.equilibrium(0.0, np.deg2rad(-120.0))                 # folded, the same shoulder angle is holdable
    with pytest.raises(ValueError, match="input bounds"):
        VSAArmModel(ArmParams(k_e=0.05)).equilibrium(-np.pi / 2, np.pi / 2)
    with pytest.raises(ValueError, match="stops"):
        m.equilibrium(-np.pi / 2, 3.0)
    with pytest.raises(ValueError, match="delta_min"):
        m.equilibrium(-np.pi / 2, 0.0, delta_min=-0.01)


def test_arm_constraint_rows_and_params():
    m = VSAArmModel()
    assert len(m.state_names) == len(m.state_units) == len(m.state_labels) == m.n_x == 8 and m.n_y == 4
    for e in m.encoders:
        assert m.state_names[e.angle_index] == e.name and m.state_names[e.velocity_index] == "d" + e.name
    rows = m.state_constraints
    assert rows.names == ("dtheta1", "dtheta2", "psi2", "delta1", "delta2")
    x, p = m.initial_state()[0] + np.random.default_rng(1).normal(0, 0.3, 8), m.params
    d1 = p.delta0 - p.rho * (x[0] + np.pi / 2) + p.rho_p * (x[4] - p.theta1_0)
    d2 = p.delta0 + p.rho * (x[0] + np.pi / 2) - p.rho_p * (x[5] - p.theta2_0)
    np.testing.assert_allclose(rows.values(x), [x[6], x[7], x[2], d1, d2], rtol=1e-12)
    m2 = VSAArmModel(constraints=ArmConstraints(state={}, u_lower=(-1, -1, -1), u_upper=(1, 1, 1)))
    assert m2.state_constraints.names == ("delta1", "delta2") and m2.u_upper.tolist() == [1, 1, 1]
    with pytest.raises(ValueError, match="ArmParams.b2 must be a finite number >= 0"):
        ArmParams(b2=-1.0)
    q = ArmParams().perturbed(np.random.default_rng(2), 0.1)
    ratio = q.as_vector() / ArmParams().as_vector()
    fixed = [ArmParams.field_names().index(n) for n in ("g", "delta0", "theta1_0", "theta2_0")]
    assert np.all(ratio[fixed] == 1.0) and np.all(np.abs(np.delete(ratio, fixed) - 1) <= 0.1)


def test_arm_reference():
    ref = arm_reference(Ts=0.01, duration=8.0)
    assert ref.n == 801 and ref.r.shape == (801, 4) and ref.rates == (1, 3)
    for j in (0, 2):
        np.testing.assert_allclose(ref.r[:, j + 1], np.gradient(ref.r[:, j], 0.01), rtol=0, atol=1e-12)
    t = ref.t[(ref.t >= 2.5) & (ref.t < 3.5)]            # the smooth shoulder move -60 -> -110 deg in 1 s
    s = t - 2.5
    min_jerk = -60.0 - 50.0 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    np.testing.assert_allclose(np.rad2deg(ref.r[250:350, 0]), min_jerk, atol=1e-12)
    elbow = np.rad2deg(ref.r[450:700, 2])                # the elbow swings 30 deg at 0.5 Hz from 4.5 s
    np.testing.assert_allclose(elbow, -30 + 30 * np.sin(np.pi * (ref.t[450:700] - 4.5)), atol=1e-9)
    assert ref.window(799, 4)[2:, [1, 3]].tolist() == [[0.0, 0.0], [0.0, 0.0]]     # past the end: at rest


def test_slmpc_controls_the_arm():
    """Tracks both joints far better than holding still, inside the bounds, every QP solved."""
    m = VSAArmModel()
    ref = arm_reference(duration=3.0)
    res = simulate(SLMPC(m, horizon=40, Q=(100, 0.1, 100, 0.1), R=(1e-1, 1e-1, 1e-1)), m, ref)
    assert set(res.status) == {"optimal"}
    for j in (0, 2):
        assert rmse_deg(res, j) < 0.15 * np.sqrt(np.mean(np.rad2deg(ref.r[:, j] - ref.r[0, j]) ** 2))
    rows = m.state_constraints
    assert (rows.violation(res.x) / (rows.upper - rows.lower)).max() < 1e-3
