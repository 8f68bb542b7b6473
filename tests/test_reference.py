"""vsa.lab.reference: the paper reference, windows past the end, the checks of a reference's times."""
import numpy as np
import pytest

from vsa.core.model import VSAModel
from vsa.lab.reference import Reference, paper_reference


def test_paper_reference_shape_segments_and_velocity():
    ref = paper_reference()
    assert ref.n == 1601 and ref.t[-1] == pytest.approx(16.0) and ref.rates == (1,)
    np.testing.assert_array_equal(ref.r[:, 1], np.gradient(ref.r[:, 0], 0.01))
    assert np.rad2deg(ref.r[500, 1]) == pytest.approx(-22.5, rel=1e-6)        # the ramp 4-6 s
    assert np.rad2deg(ref.r[[0, 150, 350, 1550], 0]).round(9).tolist() == [-90.0, -70.0, -65.0, -90.0]


def test_reference_stays_where_the_springs_hold_the_link():
    m, ref = VSAModel(), paper_reference()
    assert (m.params.gravity_moment * np.abs(np.cos(ref.r[:, 0]))).max() < 0.7 * m.max_holding_torque()
    for psi in np.unique(np.round(ref.r[:, 0], 6)):
        m.equilibrium(psi)                       # raises where the springs cannot hold the link


def test_window_holds_the_last_position_with_zero_velocity():
    ref = paper_reference().truncated(1.0)       # ends on the step: its last velocity is not zero
    assert ref.n == 101 and ref.r[-1, 1] != 0
    w = ref.window(95, 20)
    np.testing.assert_array_equal(w[:6], ref.r[95:])
    np.testing.assert_array_equal(w[6:], np.tile([ref.r[-1, 0], 0.0], (14, 1)))
    plain = Reference(ref.t, ref.r, ref.Ts)      # no rate columns: the last row is held as it is
    np.testing.assert_array_equal(plain.window(100, 3), np.tile(ref.r[-1], (3, 1)))


@pytest.mark.parametrize("t, message", [
    ([3.0, 1.0, 100.0, 2.0], "t must be increasing in steps of Ts = 0.01 s"),
    (np.arange(20) * 0.05, "t must be increasing in steps of Ts = 0.01 s"),
    ([], "t must have 1 to"),
])
def test_times_that_are_not_the_sampling_grid_are_refused(t, message):
    """Silent wrong before: t = [3, 1, 100, 2], or spaced 0.05 s with Ts = 0.01 s, was accepted."""
    with pytest.raises(ValueError, match=message):
        Reference(np.asarray(t, float), np.zeros((len(t), 2)), 0.01)


def test_bad_durations_and_shapes_are_refused():
    with pytest.raises(ValueError, match="Ts must be a positive"):
        paper_reference(Ts=0)
    with pytest.raises(ValueError, match="duration must be between"):
        paper_reference(duration=1e12)
    with pytest.raises(ValueError, match=r"r must have shape \(len\(t\), n_y\)"):
        Reference(np.arange(3) * 0.01, np.zeros(3), 0.01)
