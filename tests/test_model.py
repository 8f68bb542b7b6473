"""vsa.core.model: the SymPy-derived VSA model against the printed equations typed by hand."""
import pickle

import numpy as np
import pytest

from vsa.core.model import Encoder, VSAModel
from vsa.core.params import Constraints, VSAParams


@pytest.fixture(scope="module")
def model():
    return VSAModel()


def random_states(rng, n):
    x = np.column_stack([
        -np.pi / 2 + rng.uniform(-0.6, 0.6, n), rng.uniform(-3, 3, n), rng.uniform(-100, 100, n),
        0.13636 + rng.uniform(-0.5, 0.5, n), -0.13636 + rng.uniform(-0.5, 0.5, n),
        rng.uniform(-5, 5, n), rng.uniform(-5, 5, n)])
    return x, rng.uniform([-3.1, -3.1, -1.2], [3.1, 3.1, 1.2], (n, 3))


def f_by_hand(p: VSAParams, x, u):
    """Eqs. (23)-(25) typed from the paper, independently of the SymPy derivation."""
    psi, dpsi, dzeta, th1, th2, dth1, dth2 = x
    d1 = p.delta0 - p.rho * (psi + np.pi / 2) + p.rho_p * (th1 - p.theta1_0)
    d2 = p.delta0 + p.rho * (psi + np.pi / 2) - p.rho_p * (th2 - p.theta2_0)
    c1, c2 = max(d1, 0.0), max(d2, 0.0)
    T1, T2 = p.alpha1 * c1**2 + p.beta1 * c1, p.alpha2 * c2**2 + p.beta2 * c2
    M = np.array([[p.M11, p.J1_w], [p.J1_w, p.J1_w]])
    rhs = np.array([p.rho * (T1 - T2) - p.b1_l * dpsi - p.gravity_moment * np.cos(psi),
                    p.k_w * u[2] - p.b1_w * dzeta])
    acc = np.linalg.solve(M, rhs)
    th_acc = (p.K_m * u[:2] - p.b_m * np.array([dth1, dth2]) - np.array([p.rho_p * T1, -p.rho_p * T2])) / p.J_m
    return np.array([dpsi, acc[0], acc[1], dth1, dth2, th_acc[0], th_acc[1]])


def test_f_matches_the_printed_equations(model):
    for x, u in zip(*random_states(np.random.default_rng(0), 50)):
        np.testing.assert_allclose(model.f(x, u), f_by_hand(model.params, x, u), rtol=1e-10, atol=1e-9)


def test_linearization_against_central_differences(model):
    for x, u in zip(*random_states(np.random.default_rng(1), 20)):
        if np.any(np.abs(model.compressions(x)) < 1e-4):
            continue  # the kink of a slack tendon
        f, A, B = model.linearization(x, u)
        h = 1e-6
        A_fd = np.column_stack([(model.f(x + h * e, u) - model.f(x - h * e, u)) / (2 * h) for e in np.eye(7)])
        B_fd = np.column_stack([(model.f(x, u + h * e) - model.f(x, u - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(f, model.f(x, u), rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(A, model.jacobians(x, u)[0])


@pytest.mark.parametrize("psi_deg", [-90.0, -70.0, -115.0, -125.0])
def test_equilibrium_is_a_rest_point_with_the_least_loaded_spring_at_delta0(model, psi_deg):
    x, u = model.equilibrium(np.deg2rad(psi_deg))
    np.testing.assert_allclose(model.f(x, u), 0.0, atol=1e-10)
    d = model.compressions(x)
    assert min(d) == pytest.approx(0.003, abs=1e-12) and max(d) <= 0.035
    assert x[0] == pytest.approx(np.deg2rad(psi_deg))


def test_equilibrium_outside_what_the_springs_hold(model):
    lo, hi = 0.001, 0.035     # NEE 1 at the upper bound, NEE 2 at the lower one
    assert model.max_holding_torque() == pytest.approx(
        0.013 * ((12400 * hi**2 + 1360 * hi) - (13600 * lo**2 + 1350 * lo)), rel=1e-14)
    with pytest.raises(ValueError, match="cannot hold"):   # gravity needs 1.02 N m at -30 deg
        model.equilibrium(np.deg2rad(-30.0))


def test_initial_state_feels_only_the_unequal_springs(model):
    x0, u0 = model.initial_state()
    np.testing.assert_allclose(model.compressions(x0), [0.003, 0.003], atol=1e-15)
    xd = model.f(x0, u0)
    np.testing.assert_allclose(xd[[0, 3, 4, 5, 6]], 0.0, atol=1e-12)
    tau = 0.013 * ((12400 * 0.003**2 + 1360 * 0.003) - (13600 * 0.003**2 + 1350 * 0.003))
    p = model.params
    np.testing.assert_allclose(xd[1:3], np.linalg.solve([[p.M11, p.J1_w], [p.J1_w, p.J1_w]], [tau, 0.0]), rtol=1e-9)


def test_slack_tendon_carries_no_tension_and_the_kink_is_slack(model):
    x0, u0 = model.initial_state()
    x = x0.copy()
    x[3] -= 0.01 / 0.022                      # actuator 1 back by 10 mm: delta1 = -7 mm
    assert model.compressions(x)[0] < 0 and model.tensions(x)[0] == 0.0
    np.testing.assert_allclose(model.f(x, np.zeros(3)), f_by_hand(model.params, x, np.zeros(3)), atol=1e-10)
    x[3] = model.params.theta1_0 - model.params.delta0 / model.params.rho_p     # delta1 = 0 exactly
    A, _ = model.jacobians(x, u0)
    assert -A[5, 3] * model.params.J_m / model.params.rho_p**2 == pytest.approx(
        model.nee_stiffness(model.compressions(x))[0], abs=1e-9) == 0.0


def test_nee_curves_against_the_formula_and_finite_differences(model):
    d = np.array([[0.002, 0.03], [-0.001, 0.01]])
    T = model.nee_tension(d)
    np.testing.assert_allclose(T[0], [12400 * 0.002**2 + 1360 * 0.002, 13600 * 0.03**2 + 1350 * 0.03], rtol=1e-15)
    assert T[1, 0] == 0.0
    h = 1e-7
    np.testing.assert_allclose(model.nee_stiffness(d), (model.nee_tension(d + h) - model.nee_tension(d - h)) / (2 * h),
                               rtol=1e-6)
    x0, _ = model.initial_state()
    assert model.joint_stiffness(x0) == pytest.approx(0.013**2 * (2 * 12400 * 0.003 + 1360 + 2 * 13600 * 0.003 + 1350))
    np.testing.assert_array_equal(model.nee_element_tension(2, d[:, 1]), T[:, 1])


def test_symbolic_objects_and_constraint_rows(model):
    x0, u0 = model.initial_state()
    subs = {**dict(zip(model.x_sym, x0)), **dict(zip(model.u_sym, u0)), **model.params_subs()}
    np.testing.assert_allclose(np.array(model.A_sym.subs(subs).evalf(), dtype=float), model.jacobians(x0, u0)[0],
                               rtol=1e-10, atol=1e-10)
    rows = model.state_constraints
    assert rows.names == ("dzeta1", "dtheta1", "dtheta2", "delta1", "delta2")
    np.testing.assert_allclose(rows.values(x0)[3:], model.compressions(x0))
    np.testing.assert_array_equal(model.output(np.vstack([x0, x0])), [[x0[0], 0.0]] * 2)


def test_metadata_names_units_and_encoders(model):
    assert model.n_x, model.n_u == (7, 3) and model.n_y == 2
    for name, unit in zip(model.state_names, model.state_units):
        assert unit == ("rad/s" if name.startswith("d") else "rad")
    for j, name in enumerate(model.output_names):
        assert model.C[j, model.state_index(name)] == 1.0
    assert model.encoders[1] == Encoder("zeta1", None, 2)
    for e in model.encoders:
        assert model.state_names[e.velocity_index] == "d" + e.name
        assert e.angle_index is None or model.state_names[e.angle_index] == e.name


def test_with_params_and_pickle_change_the_numbers_not_the_code(model):
    heavier = model.with_params(model.params.replace(m1_l=0.7))
    x, u = random_states(np.random.default_rng(5), 1)
    np.testing.assert_allclose(heavier.f(x[0], u[0]), f_by_hand(heavier.params, x[0], u[0]), atol=1e-9)
    assert heavier.symbols is model.symbols and model.params.m1_l == 0.559
    again = pickle.loads(pickle.dumps(heavier))
    np.testing.assert_array_equal(again.f(x[0], u[0]), heavier.f(x[0], u[0]))


def test_unknown_constraint_names_are_refused():
    with pytest.raises(ValueError, match=r"constraints: unknown quantities \['omega'\]"):
        VSAModel(constraints=Constraints(state={"omega": (-1.0, 1.0)}))


def test_a_cache_anyone_can_write_cannot_run_code_in_the_model(tmp_path):
    """Before, editing the model's cached pickle made VSAModel() execute it. Now the model is derived
    in the process (about 0.4 s) and the package has no loader that can execute data: no pickle,
    eval or exec of anything read from disk."""
    import os
    import re
    import subprocess
    import sys
    from pathlib import Path

    marker = tmp_path / "ran"
    payload = f"cos\nsystem\n(S'touch {marker}'\ntR."          # a pickle that runs a command
    for sub in ("", "models", "compiled", "sweep"):
        (tmp_path / sub).mkdir(exist_ok=True)
        for name in ("vsa.core.model.vsa_symbolic-0.pkl", "model.pkl"):
            (tmp_path / sub / name).write_text(payload)
    env = {**os.environ, "VSA_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-c", "import vsa; vsa.VSAModel().f([0] * 7, [0] * 3)"], env=env, check=True)
    assert not marker.exists()
    src = "\n".join(p.read_text() for p in (Path(__file__).parents[1] / "vsa").rglob("*.py"))
    assert not re.search(r"pickle\.loads?\(|\beval\(|\bexec\(|Unpickler", src)
