"""vsa.core.prediction: the textbook matrices and the controllers' forms against explicit rollouts."""
import numpy as np
import pytest

from vsa.core.prediction import (
    delta_matrix,
    increment_prediction,
    prediction_matrices,
    rollout,
    shift_sequence,
    trajectory_prediction,
)

n_x, n_u, n_y, n_p = 7, 3, 2, 12


@pytest.fixture(scope="module")
def system():
    rng = np.random.default_rng(2)
    A = rng.standard_normal((n_x, n_x)) * 0.3 + np.eye(n_x)
    return (A, rng.standard_normal((n_x, n_u)), rng.standard_normal((n_y, n_x)), rng.standard_normal(n_x),
            rng.standard_normal(n_x), rng.standard_normal((n_p, n_u)))


@pytest.mark.parametrize("with_D", [False, True])
def test_prediction_matrices_equal_a_rollout(system, with_D):
    A, B, C, K, x0, U = system
    D = np.random.default_rng(3).standard_normal((n_y, n_u)) if with_D else np.zeros((n_y, n_u))
    X = rollout(A, B, K, x0, U)                                   # x^0 .. x^{n_p}
    pr = prediction_matrices(A, B, C, D, n_p)
    np.testing.assert_allclose(pr.P @ x0 + pr.H @ U.ravel() + pr.E @ K, (X[:n_p] @ C.T + U @ D.T).ravel(),
                               rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(pr.P_x @ x0 + pr.H_x @ U.ravel() + pr.E_x @ K, X.ravel(), rtol=1e-10, atol=1e-9)
    assert pr.n_p == n_p
    np.testing.assert_allclose(pr.P[n_y:2 * n_y], C @ A)          # the printed C A^2 is a typo
    if not with_D:   # the first error depends on no input, no error on the last input
        assert np.all(pr.H[:n_y] == 0) and np.all(pr.H[:, -n_u:] == 0)


def test_increment_prediction_is_the_rollout_of_the_summed_increments(system):
    A, B, C, K, x0, dU = system
    u_prev = np.array([0.3, -0.2, 0.1])
    pred = increment_prediction(A, B, K, x0, u_prev, n_p)
    X = rollout(A, B, K, x0, u_prev + np.cumsum(dU, axis=0))
    np.testing.assert_allclose(pred.states(dU.ravel()), X, rtol=1e-10, atol=1e-9)
    # equal to the textbook form P_x x + H_x (ubar + Delta du) + E_x K
    pr = prediction_matrices(A, B, C, np.zeros((n_y, n_u)), n_p)
    Gamma = pr.H_x @ delta_matrix(n_p, n_u)
    np.testing.assert_allclose(pred.Gamma.reshape(-1, n_p * n_u), Gamma, rtol=1e-10, atol=1e-9)
    # the gathered sensitivities are the products with Gamma, with and without move blocking
    M = C
    np.testing.assert_allclose(pred.sensitivity(M, 1), np.matmul(M, pred.Gamma[1:]), rtol=1e-12, atol=1e-12)
    cols = (0, 2, 7)
    keep = (np.array(cols)[:, None] * n_u + np.arange(n_u)).ravel()
    np.testing.assert_allclose(pred.sensitivity(M, 0, cols), np.matmul(M, pred.Gamma[:-1][:, :, keep]),
                               rtol=1e-12, atol=1e-12)


def test_trajectory_prediction_is_the_rollout_of_the_time_varying_model():
    rng = np.random.default_rng(4)
    A, B, d = rng.standard_normal((n_p, n_x, n_x)) * 0.3, rng.standard_normal((n_p, n_x, n_u)), \
        rng.standard_normal((n_p, n_x))
    dx0, du = rng.standard_normal(n_x), rng.standard_normal((n_p, n_u))
    X = [dx0]
    for i in range(n_p):
        X.append(A[i] @ X[-1] + B[i] @ du[i] + d[i])
    np.testing.assert_allclose(trajectory_prediction(A, B, d, dx0).states(du.ravel()), np.array(X), rtol=1e-11,
                               atol=1e-11)


def test_delta_and_shift():
    u_prev, du = np.array([1.0, -1.0]), np.arange(6.0)
    u = np.tile(u_prev, 3) + delta_matrix(3, 2) @ du
    np.testing.assert_array_equal(u.reshape(3, 2), u_prev + np.cumsum(du.reshape(3, 2), axis=0))
    np.testing.assert_array_equal(shift_sequence(np.arange(6).reshape(3, 2)), [[2, 3], [4, 5], [4, 5]])
