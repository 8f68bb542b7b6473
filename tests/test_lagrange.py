"""Tests of vsa.core.lagrange: textbook mechanisms; the VSA derivation against the paper's eqs. (23)-(25)."""
import numpy as np
import pytest
import sympy as sp

from vsa.core.lagrange import (
    euler_lagrange,
    gravity_potential,
    planar_kinetic_energy,
    rayleigh_dissipation,
    virtual_work_forces,
    vsa_lagrangian,
)
from vsa.core.model import VSAModel, vsa_symbolic


def _zero(expr):
    return sp.simplify(expr) == 0


def test_simple_pendulum_against_textbook():
    """(m l^2 + J) th'' + b th' + m g l sin th = tau for a pendulum hanging at th = 0."""
    th, w, m, l, J, g, b, tau = sp.symbols("theta omega m l J g b tau", positive=True)
    pos = [l * sp.sin(th), -l * sp.cos(th)]
    eom = euler_lagrange(planar_kinetic_energy(m, J, pos, th, [th], [w]), gravity_potential(m, pos, g),
                         [th], [w], Q_gen=[tau], damping=rayleigh_dissipation([b], [w]))
    assert _zero(eom.M[0, 0] - (m * l**2 + J))
    assert _zero(eom.h[0] - (b * w + m * g * l * sp.sin(th)))
    assert eom.Q[0] == tau
    assert _zero(eom.accelerations()[0] - (tau - b * w - m * g * l * sp.sin(th)) / (m * l**2 + J))


def test_cart_pole_against_textbook():
    """Cart M at s (force f), point mass m on a massless pole of length l, angle th from upright:

    (M + m) s'' + m l cos(th) th'' - m l sin(th) th'^2 = f,  m l cos(th) s'' + m l^2 th'' - m g l sin(th) = 0.
    """
    s, th, v, w, M, m, l, g, f = sp.symbols("s theta v omega M m l g f", real=True)
    q, dq = [s, th], [v, w]
    bob = [s + l * sp.sin(th), l * sp.cos(th)]
    T = planar_kinetic_energy(M, 0, [s, 0], 0, q, dq) + planar_kinetic_energy(m, 0, bob, 0, q, dq)
    eom = euler_lagrange(T, gravity_potential(m, bob, g), q, dq, Q_gen=virtual_work_forces([f], [s], q))
    M_book = sp.Matrix([[M + m, m * l * sp.cos(th)], [m * l * sp.cos(th), m * l**2]])
    h_book = sp.Matrix([-m * l * sp.sin(th) * w**2, -m * g * l * sp.sin(th)])
    assert all(_zero(e) for e in eom.M - M_book) and all(_zero(e) for e in eom.h - h_book)
    assert list(eom.Q) == [f, 0]
    assert all(_zero(e) for e in M_book * eom.accelerations() + h_book - sp.Matrix([f, 0]))


def test_double_pendulum_energy_is_conserved():
    """Without friction and forces, dE/dt = 0 along the derived dynamics (an independent check)."""
    a, b, wa, wb = sp.symbols("a b w_a w_b", real=True)
    m1, m2, l1, l2, g = sp.Rational(1), sp.Rational(2), sp.Rational(1, 2), sp.Rational(1, 3), sp.Rational(981, 100)
    q, dq = [a, b], [wa, wb]
    p1 = [l1 * sp.sin(a), -l1 * sp.cos(a)]
    p2 = [p1[0] + l2 * sp.sin(a + b), p1[1] - l2 * sp.cos(a + b)]
    T = planar_kinetic_energy(m1, 0, p1, a, q, dq) + planar_kinetic_energy(m2, 0, p2, a + b, q, dq)
    V = gravity_potential(m1, p1, g) + gravity_potential(m2, p2, g)
    acc = euler_lagrange(T, V, q, dq, simplify=False).accelerations()
    E = T + V
    dE = sum(sp.diff(E, qi) * vi for qi, vi in zip(q, dq)) + sum(sp.diff(E, vi) * ai for vi, ai in zip(dq, acc))
    f = sp.lambdify([a, b, wa, wb], dE)
    for state in np.random.default_rng(0).uniform(-3, 3, (10, 4)):
        assert abs(f(*state)) < 1e-10


def test_virtual_work_and_the_checks_that_matter():
    psi, rho, T, x, v = sp.symbols("psi rho T x v")
    assert virtual_work_forces([-T], [-rho * psi], [psi])[0] == rho * T      # a tendon's torque
    assert virtual_work_forces([], [], [psi]) == sp.zeros(1, 1)
    with pytest.raises(ValueError, match="V must not depend"):
        euler_lagrange(v**2, v * x, [x], [v])
    with pytest.raises(ValueError, match="quadratic"):
        euler_lagrange(v**4, 0, [x], [v])
    with pytest.raises(ValueError, match="Q_gen"):
        euler_lagrange(v**2, 0, [x], [v], Q_gen=[1, 2])


# ---- the paper's robot: the derivation against eqs. (23)-(25) as typed in vsa.core.model -------
@pytest.fixture(scope="module")
def derived():
    return vsa_lagrangian(), vsa_symbolic()


def test_vsa_derivation_equals_eqs_23_to_25(derived):
    """M, the gravity/friction terms and the right-hand side F agree with vsa_symbolic exactly."""
    d, S = derived
    eom = d["eom"]
    assert d["p"] == VSAModel().p_sym and d["x"] == tuple(S["x"]) and d["u"] == tuple(S["u"])
    dpsi1, dzeta1 = d["x"][1:3]
    # eq. (23): link + wheel, M psi'' + B psi' + N = T; eq. (24): motors, Jm theta'' + Bm theta' + Vm = Sm I
    assert eom.M[:2, :2] - S["M"] == sp.zeros(2, 2) and eom.M[2:, 2:] - S["Jm"] == sp.zeros(2, 2)
    assert all(_zero(e) for e in eom.h[:2, 0] - (S["Bf"] * sp.Matrix([dpsi1, dzeta1]) + S["N"]))
    assert all(_zero(e) for e in eom.Q[:2, 0] - S["Tau"])
    assert all(_zero(e) for e in (eom.Q[2:, 0] - eom.h[2:, 0])
               - (S["Sm"] * sp.Matrix(d["u"][:2]) - S["Bm"] * sp.Matrix(d["x"][5:7]) - S["Vm"]))
    for k in ("delta1", "delta2", "T1", "T2"):
        assert _zero(d[k] - S[k])
    # eq. (25), with the slack-aware compressions max(delta_i, 0) as symbols (fast and exact)
    (mx1,), (mx2,) = S["T1"].atoms(sp.Max), S["T2"].atoms(sp.Max)
    rep = {mx1: sp.Symbol("c1"), mx2: sp.Symbol("c2")}
    assert (d["F"].xreplace(rep) - S["F"].xreplace(rep)).applyfunc(sp.simplify) == sp.zeros(7, 1)
    assert not d["F"].xreplace(rep).has(sp.Max)       # the compressions enter through max(delta_i, 0) only


def test_vsa_derivation_equals_the_model_numerically(derived):
    d, _ = derived
    m = VSAModel()
    f = sp.lambdify(list(d["x"]) + list(d["u"]), list(d["F"].subs(m.params_subs())), modules=[{"Max": max}, "math"])
    rng = np.random.default_rng(3)
    x0 = m.initial_state()[0]
    for _ in range(20):                               # some with a slack tendon
        x = x0 + rng.uniform(-1, 1, 7) * [0.5, 3, 100, 0.2, 0.2, 4, 4]
        u = rng.uniform(m.u_lower, m.u_upper)
        np.testing.assert_allclose(np.array(f(*x, *u), float).ravel(), m.f(x, u), rtol=1e-11, atol=1e-9)
