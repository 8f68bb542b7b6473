"""vsa.core.discretize against python-control, scipy and the flow of the VSA's affine model."""
import control
import numpy as np
import pytest
import scipy.signal
from scipy.integrate import solve_ivp

from vsa.core.discretize import discretize, discretize_eq9, discretize_euler
from vsa.core.linearize import linearize
from vsa.core.model import VSAModel


def random_system(rng, n, m, singular=False):
    A = rng.standard_normal((n, n))
    if singular:
        A[:, 0] = 0.0              # a pure integrator: A_c singular
    return A, rng.standard_normal((n, m)), rng.standard_normal(n)


@pytest.mark.parametrize("singular", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_against_python_control_c2d(seed, singular):
    A, B, K = random_system(np.random.default_rng(seed), 5, 2, singular)
    A_d, B_d, K_d = discretize(A, B, K, 0.05)
    # K is a constant extra input: discretize [B, K] with c2d
    sysd = control.c2d(control.ss(A, np.column_stack([B, K]), np.eye(5), 0), 0.05, method="zoh")
    np.testing.assert_allclose(A_d, sysd.A, atol=1e-12)
    np.testing.assert_allclose(B_d, sysd.B[:, :2], atol=1e-12)
    np.testing.assert_allclose(K_d, sysd.B[:, 2], atol=1e-12)
    np.testing.assert_allclose(B_d, scipy.signal.cont2discrete((A, B, np.eye(5), np.zeros((5, 2))), 0.05)[1],
                               atol=1e-12)


def test_eq9_agrees_when_invertible_and_refuses_when_singular():
    rng = np.random.default_rng(7)
    A, B, K = random_system(rng, 4, 2)
    for a, b in zip(discretize(A, B, K, 0.01), discretize_eq9(A, B, K, 0.01)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    with pytest.raises(ValueError, match="singular"):
        discretize_eq9(*random_system(rng, 4, 2, singular=True), 0.01)


def test_exact_discretization_is_the_flow_of_the_vsa_affine_model_and_euler_is_not():
    m = VSAModel()
    x0, u0 = m.equilibrium(np.deg2rad(-80))
    x0 = x0 + np.array([0.02, 0.1, 1.0, 0.0, 0.0, 0.2, 0.0])
    lin = linearize(m, x0, u0)
    u = u0 + np.array([0.3, -0.2, 0.5])
    sol = solve_ivp(lambda t, x: lin.f(x, u), (0, 0.01), x0, rtol=1e-12, atol=1e-12).y[:, -1]
    A_d, B_d, K_d = discretize(lin.A_c, lin.B_c, lin.K, 0.01)
    np.testing.assert_allclose(A_d @ x0 + B_d @ u + K_d, sol, atol=1e-9)
    A_e, B_e, K_e = discretize_euler(lin.A_c, lin.B_c, lin.K, 0.01)
    assert np.linalg.norm(A_e @ x0 + B_e @ u + K_e - sol) > 1e-5
