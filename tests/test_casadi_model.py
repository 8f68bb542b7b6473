"""vsa.core.casadi_model: the CasADi translation equals the numeric SymPy model and the plant's RK4."""
import casadi as ca
import numpy as np
import pytest
import sympy as sp

from vsa.core.casadi_model import discrete_dynamics, sympy_to_casadi, to_casadi
from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel


@pytest.fixture(scope="module")
def model():
    return VSAModel()


def states(model, n, seed):
    rng = np.random.default_rng(seed)
    x0, _ = model.initial_state()
    return (x0 + rng.normal(scale=[0.3, 1.0, 20.0, 0.3, 0.3, 1.0, 1.0], size=(n, 7)),
            rng.uniform(model.u_lower, model.u_upper, size=(n, 3)))


def test_casadi_model_and_its_jacobians_equal_the_sympy_model(model):
    F = to_casadi(model)
    xs, us = ca.SX.sym("x", 7), ca.SX.sym("u", 3)
    J = ca.Function("J", [xs, us], [ca.jacobian(F(xs, us), xs), ca.jacobian(F(xs, us), us)])
    for x, u in zip(*states(model, 20, 0)):
        f, A, B = model.linearization(x, u)
        np.testing.assert_allclose(np.array(F(x, u)).ravel(), f, rtol=1e-12, atol=1e-10)
        if np.all(np.abs(model.compressions(x)) > 1e-6):      # away from a tendon's kink
            Ac, Bc = (np.array(v) for v in J(x, u))
            np.testing.assert_allclose(Ac, A, rtol=1e-10, atol=1e-8)
            np.testing.assert_allclose(Bc, B, rtol=1e-12, atol=1e-12)


def test_sympy_to_casadi_nodes():
    x, y = sp.symbols("x y")
    xs, ys = ca.SX.sym("x"), ca.SX.sym("y")
    exprs = [sp.Max(x, 0) ** 2, sp.sqrt(y) + 1 / x, sp.atan2(y, x), sp.Piecewise((x, x > 0), (-x, True)),
             sp.Min(x, y, 0.5), sp.exp(x) * sp.cos(sp.pi * y)]
    g = ca.Function("g", [xs, ys], sympy_to_casadi(exprs, {x: xs, y: ys}))
    for xv, yv in [(-1.5, 2.0), (0.7, 0.25)]:
        want = [float(e.subs({x: xv, y: yv})) for e in exprs]
        np.testing.assert_allclose([float(v) for v in g(xv, yv)], want, rtol=1e-14)
    with pytest.raises(NotImplementedError, match="gamma"):
        sympy_to_casadi([sp.gamma(x)], {x: xs})


@pytest.mark.parametrize("substeps", [1, 2])
def test_discrete_dynamics_is_the_plant_integrator_with_the_disturbance_added(model, substeps):
    Phi = discrete_dynamics(to_casadi(model), 0.01, substeps)
    w = np.array([0.0, 2.0, -3.0, 0.0, 0.0, 0.5, -0.5])
    for x, u in zip(*states(model, 5, 1)):
        np.testing.assert_allclose(np.array(Phi(x, u, 0)).ravel(), rk4_step(model.f, x, u, 0.01, substeps),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.array(Phi(x, u, w)).ravel(),
                                   rk4_step(lambda a, b: model.f(a, b) + w, x, u, 0.01, substeps),
                                   rtol=1e-12, atol=1e-12)
