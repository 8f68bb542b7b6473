"""vsa.lab.metrics against values computed by hand."""
from types import SimpleNamespace

import numpy as np
import pytest

from vsa.core.model import VSAModel
from vsa.lab.metrics import constraint_violations, rmse_deg, summarize, timing_ms, total_variation


def test_rmse_timing_and_total_variation_by_hand():
    y = np.deg2rad([[1.0, 0.0], [-3.0, 5.0]])
    res = SimpleNamespace(y=y, r=np.zeros((2, 2)))
    assert rmse_deg(res) == pytest.approx(np.sqrt((1 + 9) / 2), rel=1e-14)
    assert rmse_deg(res, 1) == pytest.approx(np.sqrt(25 / 2), rel=1e-14)
    t = timing_ms(np.arange(1, 101) * 1e-3)
    assert (t["mean"], t["median"], t["max"]) == pytest.approx((50.5, 50.5, 100.0))
    assert t["p99"] == pytest.approx(99.01)
    np.testing.assert_array_equal(total_variation(np.array([[0.0, 1], [2, 1], [1, 3]])), [3.0, 2.0])


def test_violations_and_summary():
    m = VSAModel()
    x0, u0 = m.initial_state()
    x = np.vstack([x0, x0])
    x[1, 5] = 7.0                                   # dtheta1 2 rad/s above its bound
    res = SimpleNamespace(t=np.arange(2) * 0.01, x=x, u=np.array([u0, [3.3, 0.0, -1.5]]), y=m.output(x),
                          r=m.output(x), compute_time=np.array([1e-4, 3e-4]), status=np.array(["optimal"] * 2))
    v = constraint_violations(res, m)
    assert v["dtheta1"] == pytest.approx(2.0) and v["I1"] == pytest.approx(0.2) and v["Iw"] == pytest.approx(0.3)
    assert v["delta1"] == v["dzeta1"] == v["I2"] == 0.0
    s = summarize(res, m)
    assert s["rmse_deg"] == 0.0 and s["status_counts"] == {"optimal": 2} and s["n"] == 2
