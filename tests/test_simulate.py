"""vsa.lab.simulate and vsa.core.integrators: the plant's RK4 against solve_ivp, the loop's records."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel
from vsa.core.slmpc import SLMPC
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import SimResult, simulate


def test_rk4_is_fourth_order_against_solve_ivp():
    m = VSAModel()
    x, u = m.equilibrium(np.deg2rad(-80))
    x, u = x + np.array([0.1, 1.0, 20.0, 0.05, -0.05, 2.0, -2.0]), u + np.array([1.0, -1.0, 0.8])
    exact = solve_ivp(lambda t, z: m.f(z, u), (0, 0.01), x, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    err2, err4 = (np.abs(rk4_step(m.f, x, u, 0.01, n) - exact).max() for n in (2, 4))
    assert err2 < 5e-6 and err2 / err4 > 10                  # fourth order: halving the step, error / ~16


def test_the_recorded_states_are_the_plant_driven_by_the_recorded_inputs(tmp_path):
    m = VSAModel()
    res = simulate(SLMPC(m), m, paper_reference().truncated(0.3), warmup=2)
    assert res.x.shape == (31, 7) and res.u.shape == (31, 3) and set(res.status) == {"optimal"}
    for k in (0, 17, 29):
        np.testing.assert_array_equal(res.x[k + 1], rk4_step(m.f, res.x[k], res.u[k], 0.01, 2))
    np.testing.assert_array_equal(res.y, res.x[:, :2])
    assert res.meta["backend"] == "numpy" and res.meta["settings"]["horizon"] == 20
    assert np.all(res.stage_times["total"] >= res.stage_times["solve"])
    back = SimResult.load(res.save(tmp_path / "run.npz"))
    for name in ("x", "u", "status", "qp_status", "iterations", "compute_time"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert back.meta == res.meta and back.stage_times.keys() == res.stage_times.keys()
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]


def test_mismatched_sampling_time_and_bad_initial_state_are_refused():
    m = VSAModel()
    with pytest.raises(ValueError, match="Ts=0.01 differs from the controller's 0.02"):
        simulate(SLMPC(m, Ts=0.02), m, paper_reference().truncated(0.1))
    with pytest.raises(ValueError, match="x0 must have shape"):
        simulate(SLMPC(m), m, paper_reference().truncated(0.1), x0=np.zeros(3))
