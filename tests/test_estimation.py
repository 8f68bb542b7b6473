"""Tests of vsa.lab.estimation.EKF, each against an independent computation.

* a linear model: the filter equals a textbook Kalman filter written out here with numpy;
* the nominal VSA plant with noise drawn from the filter's own Q and R: NEES in its chi^2 band;
* the quantization variance against the readings of the emulated encoders (a Monte Carlo);
* a constant link torque or link-angle offset is estimated; a lost or absurd reading is not taken;
* the two fixed bugs: exact readings are not biased by half a count, a 1e300 reading is rejected.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.stats
import sympy as sp
from threadpoolctl import threadpool_limits

import vsa.lab.estimation as estimation
from vsa.core.integrators import rk4_step
from vsa.core.model import Encoder, SymbolicModel, VSAModel
from vsa.core.params import VSAParams
from vsa.core.slmpc import SLMPC
from vsa.lab.emulation import RIG_ENCODERS, DisturbedPlant, Emulation, Sensor
from vsa.lab.estimation import EKF, NIS_GATE, EKFSettings, link_torque_matrix, quantization_variance
from vsa.lab.reference import Reference, paper_reference
from vsa.lab.robots import NoWheelVSAModel
from vsa.lab.simulate import simulate

TS = 0.01
LIN_P = dict(k=4.0, c=0.8, a=0.5, b=1.5)


@pytest.fixture(autouse=True)
def one_blas_thread():
    """Small matrices: many times slower multi-threaded (as in vsa.lab.simulate)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def linear_symbolic() -> dict:
    """q1'' = -k q1 - c q1' + a q2' + u1, q2'' = -b q2' + u2; q2 is not a state (x = [q1, dq1, dq2])."""
    q1, dq1, dq2, u1, u2, k, c, a, b = sp.symbols("q1 dq1 dq2 u1 u2 k c a b", real=True)
    F = sp.Matrix([dq1, -k * q1 - c * dq1 + a * dq2 + u1, -b * dq2 + u2])
    return dict(x=(q1, dq1, dq2), u=(u1, u2), p=(k, c, a, b), F=F, output_index=(0, 1))


class LinearModel(SymbolicModel):
    state_names, input_names, output_names = ("q1", "dq1", "dq2"), ("u1", "u2"), ("q1", "dq1")
    encoders = (Encoder("q1", 0, 1), Encoder("q2", None, 2))

    def __init__(self) -> None:
        super().__init__(np.array([LIN_P[n] for n in "kcab"]), linear_symbolic, {}, (-10.0, -10.0), (10.0, 10.0))


@pytest.mark.parametrize("disturbance", [None, "input", "output"])
@pytest.mark.parametrize("counts", [None, {"q1": 2000}])
def test_linear_model_equals_textbook_kalman_filter(disturbance, counts):
    k, c, a, b = (LIN_P[n] for n in "kcab")
    Bd_col, noise = np.array([0.0, 0.7, -0.2]), np.array([1e-3, 2e-3])
    cur, acc, dstd = np.array([0.05, 0.02]), np.array([0.3, 0.1]), 0.01
    n = 5 if disturbance else 4                      # z = [q1, dq1, dq2, q2, (d)]
    A, B, H = np.zeros((n, n)), np.zeros((n, 2)), np.zeros((2, n))
    A[0, 1], A[1, :3], A[2, 2], A[3, 2] = 1.0, [-k, -c, a], -b, 1.0
    B[1, 0] = B[2, 1] = H[0, 0] = H[1, 3] = 1.0
    if disturbance == "input":
        A[:3, 4] = Bd_col
    elif disturbance == "output":
        H[0, 4] = 1.0
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((2, n + 2))]]) * TS)    # exact ZOH
    Ad, Bdis = E[:n, :n], E[:n, n:]
    Q = Bdis @ np.diag(cur ** 2) @ Bdis.T
    Q[1, 1] += (acc[0] * TS) ** 2
    Q[2, 2] += (acc[1] * TS) ** 2
    if disturbance:
        Q[4, 4] += dstd ** 2
    var, offset = noise ** 2, np.zeros(2)
    if counts:
        q = 2 * np.pi / counts["q1"]
        var[0] += q ** 2 / 12
        offset[0] = q / 2                            # floor reading: the middle of the count
    R = np.diag(var)
    rng = np.random.default_rng(1)
    z0 = np.zeros(n)
    z0[:4] = [0.3, -0.1, 0.2, 0.0]
    P0 = np.diag(rng.uniform(0.01, 0.1, n))
    ekf = EKF(LinearModel(), TS, disturbance=disturbance, counts_per_rev=counts, noise_std=noise, current_std=cur,
              accel_std=acc, disturbance_std=dstd, x0=z0, P0=P0,
              disturbance_matrix=Bd_col[:, None] if disturbance == "input" else None)
    np.testing.assert_allclose(ekf.R, R, rtol=1e-14)
    x, P, truth = z0.copy(), P0.copy(), z0 + 0.05
    for _ in range(50):
        u = rng.normal(0.0, 1.0, 2)
        truth = Ad @ truth + Bdis @ u
        y = H @ truth + rng.normal(0.0, np.sqrt(var))
        x, P = Ad @ x + Bdis @ u, Ad @ P @ Ad.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        nu = y + offset - H @ x
        x, P = x + K @ nu, (np.eye(n) - K @ H) @ P
        np.testing.assert_allclose(ekf.step(y, u), x[:3], atol=1e-10, rtol=0)
        np.testing.assert_allclose(ekf.x_aug, x, atol=1e-10, rtol=0)
        np.testing.assert_allclose(ekf.P, P, atol=1e-10, rtol=0)
        assert ekf.nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-8) and ekf.flags == ()


def test_quantization_variance_against_the_emulated_encoder():
    """Angles drawn over 200 counts: the reading error is uniform on (-q, 0] (4 standard errors)."""
    q = 2 * np.pi / RIG_ENCODERS["psi1"]
    n = 40000
    angles = -np.pi / 2 + np.random.default_rng(3).uniform(0.0, 200 * q, n)
    sensor = Sensor(Emulation(counts_per_rev=RIG_ENCODERS), TS, VSAModel.encoders)
    err = np.empty(angles.size)
    x = np.zeros(7)
    for i, a in enumerate(angles):
        x[0] = a
        sensor.measure(x)
        err[i] = sensor.readings[0] - a
    assert abs(err.mean() / q + 0.5) < 4 / np.sqrt(12 * n)                  # the filter adds q / 2
    assert err.var() == pytest.approx(quantization_variance(8000), rel=4 * 12 * np.sqrt((1 / 80 - 1 / 144) / n))
    ekf = EKF(VSAModel(), TS, counts_per_rev=RIG_ENCODERS, noise_std=1e-4)
    np.testing.assert_allclose(np.diag(ekf.R), [(2 * np.pi / RIG_ENCODERS[e.name]) ** 2 / 12 + 1e-8
                                                for e in VSAModel.encoders], rtol=1e-14)


def _plant(model, Bd=None, d=0.0):
    """The plant with the wheel angle appended (zeta1' = dzeta1) and an optional link torque."""
    def f(z, u):
        xd = model.f(z[:7], u) + (0.0 if Bd is None else Bd * d)
        return np.concatenate([xd, [z[2]]])
    return f


def _readings(z):
    """Encoder angles psi1, zeta1, theta1, theta2 of the plant state with the wheel angle."""
    return np.array([z[0], z[7], z[3], z[4]])


def _link_torque_direction(p: VSAParams) -> np.ndarray:
    """d(x')/d(tau) for a torque on the link joint, from eq. (23) written out here."""
    M = np.array([[p.M11, p.J1_w], [p.J1_w, p.J1_w]])
    col = np.zeros(7)
    col[[1, 2]] = np.linalg.solve(M, [1.0, 0.0])
    return col


def test_nees_inside_chi2_band_on_nominal_plant():
    m = VSAModel()
    _, u = m.equilibrium(-np.pi / 2 + 0.15)          # constant currents: the link swings up ~9 deg
    x0, _ = m.initial_state()
    kw = dict(counts_per_rev=RIG_ENCODERS, quantization="round", x0=x0)
    ekf0 = EKF(m, TS, **kw)
    n, R, P0 = ekf0.n_aug, ekf0.R, ekf0.P
    vel_rows = [e.velocity_index for e in m.encoders]
    f = _plant(m)
    runs, steps = 30, 120
    nees, nis = np.empty((runs, steps)), np.empty((runs, steps))
    for r in range(runs):
        rng = np.random.default_rng(100 + r)
        ekf = EKF(m, TS, **kw)
        z = np.concatenate([x0, [0.0]]) + rng.multivariate_normal(np.zeros(n), P0)
        for k in range(steps):
            z = rk4_step(f, z, u + rng.normal(0.0, ekf0.current_std), TS, 2)
            z[vel_rows] += rng.normal(0.0, ekf0.accel_std * TS)
            ekf.step(_readings(z) + rng.normal(0.0, np.sqrt(np.diag(R))), u)
            e = z - ekf.x_aug
            nees[r, k], nis[r, k] = e @ np.linalg.solve(ekf.P, e), ekf.nis
    assert abs(z[0] - x0[0]) > 0.05                                  # the link did move
    lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], runs * n) / runs
    anees = nees.mean(axis=0)
    assert np.mean((anees >= lo) & (anees <= hi)) >= 0.85 and lo <= anees.mean() <= hi
    lo_y, hi_y = scipy.stats.chi2.ppf([0.025, 0.975], runs * 4) / runs
    assert lo_y <= nis.mean() <= hi_y


@pytest.mark.parametrize("propagation", ["affine", "rk4"])
def test_prediction_mean_against_integrated_model(propagation):
    m = VSAModel()
    x0, u0 = m.initial_state()
    z0 = np.concatenate([x0 + [0.05, 0.8, -3.0, 0.02, -0.01, 1.0, -0.5], [0.4]])
    u = u0 + [0.3, -0.2, 0.5]
    ekf = EKF(m, TS, x0=z0, propagation=propagation)
    np.testing.assert_array_equal(ekf.predict(u), ekf.x)
    if propagation == "affine":       # the exact ZOH solution of the model linearized at (z0, u)
        A = np.zeros((8, 8))
        A[:7, :7] = m.jacobians(z0[:7], u)[0]
        A[7, 2] = 1.0
        rhs0 = np.concatenate([m.f(z0[:7], u), [z0[2]]])
        lin = scipy.integrate.solve_ivp(lambda t, z: rhs0 + A @ (z - z0), (0, TS), z0, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(ekf.x_aug, lin.y[:, -1], atol=1e-9)
    else:                             # one classical RK4 step of the nonlinear model
        np.testing.assert_allclose(ekf.x_aug, rk4_step(_plant(m), z0, u, TS, 1), rtol=1e-13, atol=1e-13)
    true_end = scipy.integrate.solve_ivp(lambda t, z: _plant(m)(z, u), (0, TS), z0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ekf.x_aug, true_end.y[:, -1], atol=2e-4 if propagation == "affine" else 2e-5)


def test_predict_ahead_and_split_samples_against_integrated_model():
    m = VSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, disturbance="input", x0=x0)
    np.testing.assert_allclose(ekf.disturbance_matrix[:, 0], _link_torque_direction(m.params), rtol=1e-12)
    u = u0 + [0.5, 0.0, 0.2]
    ekf.step(_readings(np.concatenate([x0, [0.0]])), u)
    before_x, before_P = ekf.x_aug, ekf.P
    ahead = ekf.predict_ahead(u, 0.004)
    np.testing.assert_array_equal(ekf.x_aug, before_x)
    np.testing.assert_array_equal(ekf.P, before_P)
    f = _plant(m, _link_torque_direction(m.params), before_x[8])         # with the estimated torque
    sol = scipy.integrate.solve_ivp(lambda t, z: f(z, u), (0, 0.004), before_x[:8], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ahead, sol.y[:7, -1], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(ekf.predict_ahead(u, 0.0), ekf.x)
    ekf.predict(u0, 0.004)                           # the old input for 4 ms, then the new one
    ekf.predict(u, TS - 0.004)
    mid = scipy.integrate.solve_ivp(lambda t, z: f(z, u0), (0, 0.004), before_x[:8], rtol=1e-12, atol=1e-12)
    end = scipy.integrate.solve_ivp(lambda t, z: f(z, u), (0.004, TS), mid.y[:, -1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ekf.x_aug[:8], end.y[:, -1], atol=2e-4)
    assert ekf.disturbance[0] == before_x[8] and np.trace(ekf.P) > np.trace(before_P)


def test_constant_link_torque_disturbance_is_estimated():
    m = VSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, disturbance="input", counts_per_rev=RIG_ENCODERS, x0=x0)
    f = _plant(m, _link_torque_direction(m.params), 0.1)
    q = np.array([2 * np.pi / RIG_ENCODERS[e.name] for e in m.encoders])
    rng = np.random.default_rng(0)
    z, est = np.concatenate([x0, [0.0]]), []
    for k in range(600):
        u = u0 + [0.0, 0.0, 0.05 * np.sin(2 * np.pi * k * TS)]   # keep the wheel moving a little
        z = rk4_step(f, z, u, TS, 2)
        ekf.step(np.floor((_readings(z) + rng.normal(0, 2e-5, 4)) / q) * q, u)
        est.append(ekf.disturbance[0])
    last = np.array(est[-100:])                      # the last second
    assert abs(last.mean() - 0.1) < 0.002 and np.all(np.abs(last - 0.1) < 0.003)
    err = np.abs(ekf.x - z[:7])
    assert err[[0, 3, 4]].max() < 1e-3 and err[[1, 2, 5, 6]].max() < 0.05


def test_constant_link_angle_offset_is_estimated():
    m = VSAModel()
    x0, _ = m.initial_state()
    _, u_eq = m.equilibrium(-np.pi / 2 + 0.1)
    ekf = EKF(m, TS, disturbance="output", counts_per_rev=RIG_ENCODERS, x0=x0)
    assert ekf.output_disturbance_matrix[:, 0].tolist() == [1.0, 0.0, 0.0, 0.0]
    q = np.array([2 * np.pi / RIG_ENCODERS[e.name] for e in m.encoders])
    z, f = np.concatenate([x0, [0.0]]), _plant(m)
    for _ in range(800):
        z = rk4_step(f, z, u_eq, TS, 2)
        ekf.step(np.floor((_readings(z) + [0.02, 0, 0, 0]) / q) * q, u_eq)
    assert ekf.disturbance[0] == pytest.approx(0.02, rel=0.05) and ekf.x[0] == pytest.approx(z[0], abs=1e-3)


@pytest.mark.parametrize("lost", [None, "nan", "inf", "1e300"])
def test_lost_or_absurd_reading_predicts_through_and_flags(lost):
    m = VSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, disturbance="input", x0=x0)
    y0 = _readings(np.concatenate([x0, [0.0]]))
    for _ in range(5):
        ekf.step(y0, u0)
    ref = copy.deepcopy(ekf)
    y = None if lost is None else y0 + np.array([0.0, {"nan": np.nan, "inf": np.inf, "1e300": 1e300}[lost], 0, 0])
    for _ in range(3):
        ekf.step(y, u0)
        ref.predict(u0)
        assert ekf.flags == (("outlier",) if lost == "1e300" else ("lost_measurement",))
        assert np.all(np.isfinite(ekf.x_aug)) and np.all(np.isfinite(ekf.P))
        np.testing.assert_array_equal(ekf.x_aug, ref.x_aug)
        np.testing.assert_array_equal(ekf.P, ref.P)
    ekf.step(y0, u0)
    assert ekf.flags == () and np.isfinite(ekf.nis)


def test_bug_exact_readings_are_not_biased_by_half_a_count():
    """Bug (a): without an emulation the readings are exact, but the old default (the rig's counts,
    floor quantization) added half a count, 3.9e-4 rad on psi1. Now counts_per_rev=None: no offset."""
    m = VSAModel()
    x_eq, u_eq = m.equilibrium(-np.pi / 2 + 0.1)
    y = np.array([x_eq[0], 0.0, x_eq[3], x_eq[4]])
    default, rig = EKF(m, TS, x0=x_eq), EKF(m, TS, counts_per_rev=RIG_ENCODERS, x0=x_eq)
    for _ in range(200):
        default.step(y, u_eq)
        rig.step(y, u_eq)
    assert abs(default.x[0] - x_eq[0]) < 1e-12
    assert 0.9 < (rig.x[0] - x_eq[0]) / (np.pi / RIG_ENCODERS["psi1"]) < 1.0       # the old bias: ~q / 2
    np.testing.assert_array_equal(np.diag(default.R), estimation.EXACT_READING_STD ** 2)
    res = simulate(SLMPC(m), m, paper_reference(duration=1.5), estimator=EKF(m, TS))    # exact readings
    assert np.abs(res.x_est[:, 0] - res.x[:, 0]).max() < 1e-9


def test_bug_an_absurd_reading_is_rejected_by_the_nis_gate():
    """Bug (b): a reading of 1e300 was taken (the estimate became 1e300). Now its NIS exceeds the gate."""
    m = VSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, counts_per_rev=RIG_ENCODERS, x0=x0)
    ekf.step(np.array([1e300, 0.0, x0[3], x0[4]]), u0)
    assert ekf.flags == ("outlier",) and not ekf.nis <= NIS_GATE and np.abs(ekf.x - x0).max() < 1e-3
    # the gate is an innovation of 1e6 standard deviations: 1.5e6 are rejected, 0.5e6 taken
    ekf = EKF(m, TS, x0=x0)
    for sigmas, flags in ((1.5e6, ("outlier",)), (0.5e6, ())):
        ekf.predict(u0)
        S_inv = np.linalg.inv(ekf.H @ ekf.P @ ekf.H.T + ekf.R)
        ekf.update(ekf.H @ ekf.x_aug + [sigmas / np.sqrt(S_inv[0, 0]), 0, 0, 0])
        assert ekf.flags == flags and ekf.nis == pytest.approx(sigmas**2, rel=1e-6)


class Recording(EKF):
    """An EKF that keeps the NIS and the flags of every update."""

    def _update(self, y):
        super()._update(y)
        self.log = getattr(self, "log", []) + [(self.nis, self.flags)]


def _gate_margin(plant, duration, **est):
    m = VSAModel()
    ekf = Recording(m, TS, counts_per_rev=RIG_ENCODERS, **est)
    simulate(SLMPC(m), plant, paper_reference(duration=duration), estimator=ekf, delay_compensation=True,
             emulation=Emulation(counts_per_rev=RIG_ENCODERS, delay=0.00125))
    nis = np.array([n for n, _ in ekf.log])
    assert all(flags == () for _, flags in ekf.log)
    return nis.max()


def test_the_paper_emulated_loop_never_trips_the_gate():
    """The rig (encoders, the paper's 1.25 ms delay, compensated): the NIS stays 100x below the gate."""
    assert _gate_margin(VSAModel(), 4.0) < NIS_GATE / 100


@pytest.mark.slow
def test_the_mismatched_loops_of_chapter_11b_never_trip_the_gate():
    """The plant of chapter 11b's Monte Carlo (20 % parameter errors) with the largest NIS: the plain
    filter loses the link there (NIS 7.5e9), still 100x below the gate."""
    plant = VSAModel(VSAParams().perturbed(np.random.default_rng(377217572), 0.2))
    assert _gate_margin(plant, 16.0) < NIS_GATE / 100


def test_one_linearize_and_one_discretize_per_step(monkeypatch):
    calls = {"linearize": 0, "discretize": 0}

    def counted(name, fn):
        def wrapper(*args):
            calls[name] += 1
            return fn(*args)
        return wrapper

    for name in calls:
        monkeypatch.setattr(estimation, name, counted(name, getattr(estimation, name)))
    m = VSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, disturbance="input", x0=x0)
    for _ in range(3):
        ekf.step(_readings(np.concatenate([x0, [0.0]])), u0)
    ekf.predict_ahead(u0, 0.002)
    assert calls == {"linearize": 3, "discretize": 3}


def test_model_without_extra_angles():
    m = NoWheelVSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, disturbance="output", counts_per_rev={n: RIG_ENCODERS[n] for n in ("psi1", "theta1", "theta2")},
              x0=x0)
    assert ekf.n_aug == m.n_x + 1 and ekf.n_meas == 3 and ekf.aug_names[-1] == "d"
    np.testing.assert_array_equal(np.diag(ekf.R), [quantization_variance(RIG_ENCODERS[e.name]) for e in m.encoders])
    np.testing.assert_array_equal(ekf.H[:, [0, 2, 3, 6]], np.column_stack([np.eye(3), [1, 0, 0]]))
    assert np.all(np.isfinite(ekf.step(x0[[0, 2, 3]], u0)))
    with pytest.raises(ValueError, match="disturbance_matrix"):     # no inertia matrix to derive it from
        EKF(m, TS, disturbance="input")


@pytest.mark.parametrize("kw, name", [
    (dict(noise_std=-1e-3), "noise_std"), (dict(noise_std=[1e-3, 1e-3]), "noise_std"),
    (dict(current_std=[0.1, -0.1, 0.1]), r"current_std\[1\]"), (dict(accel_std=np.nan), "accel_std"),
    (dict(disturbance="both"), "disturbance"), (dict(quantization="ceil"), "quantization"),
    (dict(propagation="euler"), "propagation"), (dict(counts_per_rev={"psi2": 100}), "counts_per_rev"),
    (dict(counts_per_rev={"psi1": -5}), "counts_per_rev"),
    (dict(disturbance_matrix=np.ones((7, 1))), "disturbance_matrix"),
    (dict(disturbance="input", disturbance_matrix=np.ones((3, 1))), "disturbance_matrix"),
    (dict(P0=-np.eye(8)), "P0"), (dict(x0=np.zeros(5)), "x0"), (dict(horizon=3), "horizon")])
def test_bad_options_are_refused_naming_them(kw, name):
    with pytest.raises(ValueError, match=name):
        EKF(VSAModel(), TS, **kw)


def test_bad_calls_are_refused_before_the_filter_changes():
    m = VSAModel()
    x0, u0 = m.initial_state()
    ekf = EKF(m, TS, x0=x0)
    y = _readings(np.concatenate([x0, [0.0]]))
    for call, name in [(lambda: ekf.step(y[:3], u0), "y"), (lambda: ekf.step(y, u0[:2]), "u"),
                       (lambda: ekf.predict(u0, 2 * TS), "dt"), (lambda: ekf.predict(u0, 0.0), "dt"),
                       (lambda: ekf.predict_ahead(u0, -1e-3), "delay"), (lambda: EKF(m, -0.01), "Ts"),
                       (lambda: EKF(m, TS, settings=EKFSettings(), disturbance="x"), "disturbance")]:
        with pytest.raises(ValueError, match=rf"\b{name}\b"):
            call()
    np.testing.assert_array_equal(ekf.x, x0)


def test_offset_free_tracking_removes_a_constant_link_torque():
    """0.1 N m on the link joint, constant reference: no steady error with the disturbance state."""
    m = VSAModel()
    t = np.arange(0.0, 4.0, TS)
    ref = Reference.from_positions(t, [np.full_like(t, -np.pi / 2 + np.deg2rad(10.0))], TS)
    plant = DisturbedPlant(m, link_torque_matrix(m) @ [0.1])
    errs = {}
    for kind in (None, "input"):
        res = simulate(SLMPC(m), plant, ref, emulation=Emulation(counts_per_rev=RIG_ENCODERS),
                       estimator=EKF(m, TS, disturbance=kind, counts_per_rev=RIG_ENCODERS))
        errs[kind] = np.abs(np.rad2deg(res.x[-50:, 0] - res.r[-50:, 0]))
        if kind == "input":
            np.testing.assert_allclose(res.disturbance_est[-50:, 0], 0.1, rtol=0.05)
    assert errs["input"].max() < 0.05 and errs[None].mean() > 10 * errs["input"].mean()
