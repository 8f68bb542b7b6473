"""Tests of vsa.lab.emulation: the sensor against readings computed by hand, the delay in the closed loop."""
import numpy as np
import pytest

from vsa.core.integrators import rk4_step
from vsa.core.model import VSAModel
from vsa.core.slmpc import SLMPC
from vsa.lab.emulation import RIG_ENCODERS, DisturbedPlant, Emulation, Sensor
from vsa.lab.reference import paper_reference
from vsa.lab.robots import NoWheelVSAModel
from vsa.lab.simulate import simulate

ENC = VSAModel.encoders
TS = 0.01


def floor_read(angle, counts):
    q = 2 * np.pi / counts
    return np.floor(angle / q) * q


def test_quantization_and_backward_difference():
    s = Sensor(Emulation(counts_per_rev={"psi1": 8000, "theta1": 40500}, velocity="difference"), TS, ENC)
    q = 2 * np.pi / 8000
    x0 = np.zeros(7)
    x0[0], x0[1] = 10.4 * q, 0.3
    x1 = x0.copy()
    x1[0] = 13.9 * q
    m0 = s.measure(x0)
    assert m0[0] == pytest.approx(10 * q, rel=1e-12) and m0[1] == 0.3     # first sample: the true velocity
    m1 = s.measure(x1)
    assert m1[0] == pytest.approx(13 * q, rel=1e-12)
    assert m1[1] == pytest.approx(3 * q / TS, rel=1e-9)                     # difference of the counts
    np.testing.assert_array_equal(s.readings, [m1[0], 0.0, 0.0, 0.0])


def test_wheel_angle_is_integrated_by_the_trapezoid_rule():
    s = Sensor(Emulation(velocity="difference"), TS, ENC)
    speeds = [100.0, 120.0, 90.0]
    angle = 0.0
    for k, w in enumerate(speeds):
        x = np.zeros(7)
        x[2] = w
        meas = s.measure(x)
        if k:
            angle += 0.5 * TS * (speeds[k - 1] + w)
            assert meas[2] == pytest.approx(0.5 * (speeds[k - 1] + w), rel=1e-12)
        assert s.readings[1] == pytest.approx(angle, rel=1e-12, abs=1e-15)


def test_noise_then_floor_in_the_order_of_the_encoders_seeded():
    """Noise is drawn per encoder in model order, then quantized: the same stream as a fresh generator."""
    e = Emulation(counts_per_rev=RIG_ENCODERS, noise_std=1e-3, seed=4)
    rng = np.random.default_rng(4)
    x = VSAModel().initial_state()[0]
    s = Sensor(e, TS, ENC)
    for _ in range(3):
        s.measure(x)
        angles = [x[0], 0.0, x[3], x[4]]
        by_hand = [floor_read(a + rng.normal(0.0, 1e-3), RIG_ENCODERS[n.name]) for a, n in zip(angles, ENC)]
        np.testing.assert_array_equal(s.readings, by_hand)


def test_velocity_filter_is_the_first_order_low_pass():
    tau = 0.05
    raw = Sensor(Emulation(noise_std=1e-3, velocity="difference", seed=1), TS, ENC)
    filt = Sensor(Emulation(noise_std=1e-3, velocity="difference", velocity_tau=tau, seed=1), TS, ENC)
    x = np.zeros(7)
    a, v = TS / (tau + TS), 0.0
    for k in range(50):
        r, f = raw.measure(x)[1], filt.measure(x)[1]
        v = 0.0 if k == 0 else v + a * (r - v)          # the same readings, filtered by hand
        assert f == pytest.approx(v, rel=1e-12, abs=1e-15)


def test_sensor_of_the_six_state_robot_reads_its_own_channels():
    m = NoWheelVSAModel()
    cpr = {"theta1": 40500, "theta2": 1000}
    s = Sensor(Emulation(counts_per_rev=cpr, velocity="difference"), TS, m.encoders)
    rng = np.random.default_rng(7)
    x0 = m.initial_state()[0] + rng.normal(0.0, 0.05, 6)
    x1 = x0 + rng.normal(0.0, 0.01, 6)
    y0, y1 = s.measure(x0), s.measure(x1)
    for x, y in ((x0, y0), (x1, y1)):
        assert y[2] == floor_read(x[2], 40500) and y[3] == floor_read(x[3], 1000) and y[0] == x[0]
    np.testing.assert_array_equal(y0[[1, 4, 5]], x0[[1, 4, 5]])
    assert y1[4] == pytest.approx((floor_read(x1[2], 40500) - floor_read(x0[2], 40500)) / TS, rel=1e-12)
    assert y1[1] == pytest.approx((x1[0] - x0[0]) / TS, rel=1e-12)


def test_delay_of_a_whole_sample_holds_the_previous_input():
    m = VSAModel()
    x0, u0 = m.initial_state()

    class Steps:
        Ts, horizon, name = TS, 20, "steps"
        diagnostics = SLMPC(m).diagnostics

        def __init__(self):
            self.k = 0

        def control(self, x, u_prev, r):
            self.k += 1
            return u0 + 0.1 * self.k

        def reset(self):
            self.k = 0

    res = simulate(Steps(), m, paper_reference(duration=0.05), emulation=Emulation(delay=TS))
    np.testing.assert_allclose(res.x[1], rk4_step(m.f, x0, u0, TS, 2), rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.x[2], rk4_step(m.f, res.x[1], res.u[0], TS, 2), rtol=0, atol=1e-12)
    assert Emulation(delay="measured").input_delay(0.004, TS) == 0.004
    assert Emulation(delay=0.5).input_delay(0.0, TS) == TS and Emulation().input_delay(0.5, TS) == 0.0


def test_emulated_closed_loop_is_reproducible():
    m = VSAModel()
    ref = paper_reference(duration=0.5)
    e = Emulation(counts_per_rev=RIG_ENCODERS, noise_std=2e-4, velocity="difference", velocity_tau=0.01, seed=3)
    a, b = (simulate(SLMPC(m), m, ref, emulation=e) for _ in range(2))
    np.testing.assert_array_equal(a.x, b.x)
    c = simulate(SLMPC(m), m, ref, emulation=Emulation(**{**a.meta["emulation"], "seed": 4}))
    assert np.abs(c.u - a.u).max() > 1e-6                       # another seed, other readings


def test_disturbed_plant_adds_w_and_is_the_model_otherwise():
    m = VSAModel()
    rng = np.random.default_rng(0)
    w = rng.normal(size=7)
    p = DisturbedPlant(m, w)
    x, u = m.initial_state()[0] + rng.normal(0, 0.1, 7), rng.uniform(-1, 1, 3)
    np.testing.assert_array_equal(p.f(x, u), m.f(x, u) + w)
    assert p.encoders == m.encoders and p.n_x == 7
    with pytest.raises(ValueError, match="w must have shape"):
        DisturbedPlant(m, np.zeros(6))


@pytest.mark.parametrize("kwargs, name", [
    (dict(velocity="kalman"), "velocity"), (dict(noise_std=-1.0), "noise_std"), (dict(delay="late"), "delay"),
    (dict(delay=True), "delay"), (dict(velocity_tau="1"), "velocity_tau"), (dict(seed=1.5), "seed"),
    (dict(counts_per_rev={"psi1": 2.5}), r"counts_per_rev\['psi1'\]"), (dict(counts_per_rev=[8000]), "counts_per_rev")])
def test_bad_settings_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        Emulation(**kwargs)


def test_counts_are_copied_and_checked_against_the_encoders():
    given = {"psi1": 8000}
    e = Emulation(counts_per_rev=given)
    given["psi1"] = 1
    assert e.counts_per_rev == {"psi1": 8000}
    with pytest.raises(ValueError, match=r"unknown encoder\(s\) \['zeta1'\]"):     # no wheel on this robot
        Sensor(Emulation(counts_per_rev=RIG_ENCODERS), TS, NoWheelVSAModel.encoders)
    with pytest.raises(ValueError, match="Ts"):
        Sensor(Emulation(), 0.0, ENC)
