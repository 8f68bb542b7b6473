"""vsa.core.linearize: the affine model of eqs. (3)-(4) is exact at the point, second order near it."""
import numpy as np

from vsa.core.linearize import linearize
from vsa.core.model import VSAModel


def test_affine_model_is_exact_at_the_operating_point_and_second_order_near_it():
    m = VSAModel()
    x_op, u_op = m.equilibrium(np.deg2rad(-75.0))
    x_op = x_op + np.array([0.05, 0.3, 10.0, 0.01, -0.02, 0.5, -0.4])    # not a rest point
    lin = linearize(m, x_op, u_op)
    np.testing.assert_allclose(lin.f(x_op, u_op), m.f(x_op, u_op), atol=1e-12)
    d = np.random.default_rng(0).standard_normal(7) * np.array([1, 1, 10, 0.1, 0.1, 1, 1])
    errs = [np.linalg.norm(m.f(x_op + s * d, u_op) - lin.f(x_op + s * d, u_op)) for s in (1e-2, 1e-3)]
    assert errs[1] < errs[0] / 80                 # 100 for an exactly quadratic error
    np.testing.assert_array_equal(lin.C_c, m.C)
