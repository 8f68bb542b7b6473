"""vsa.core.params: the paper's values, the checks at construction, the constraint sets."""
import dataclasses
import pickle
import re

import numpy as np
import pytest

from vsa.core.params import PAPER_CONSTRAINTS, Constraints, VSAParams


def test_paper_values_and_derived_quantities():
    p = VSAParams()
    assert (p.m1_l, p.m1_w, p.rho, p.rho_p, p.K_m) == (0.559, 0.277, 0.013, 0.022, 0.972)
    assert (p.delta0, p.theta1_0, p.theta2_0) == (0.003, 0.13636, -0.13636)
    assert p.M11 == pytest.approx(0.559 * 0.166**2 + 0.277 * 0.1**2 + 9.64e-3 + 0.35e-3, rel=1e-15)
    assert p.gravity_moment == pytest.approx(9.81 * (0.559 * 0.166 + 0.277 * 0.1), rel=1e-15)
    assert p.as_vector().tolist() == [getattr(p, f.name) for f in dataclasses.fields(p)]


@pytest.mark.parametrize("name", ["m1_l", "J1_w", "Lc1_l", "rho", "alpha2", "K_m", "delta0"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), "1", True])
def test_nonphysical_values_are_refused_naming_the_field(name, value):
    with pytest.raises(ValueError, match=f"VSAParams.{name} must be a positive finite number"):
        VSAParams(**{name: value})


def test_friction_may_be_zero_but_not_negative_and_angles_have_any_sign():
    assert VSAParams(b_m=0.0).b_m == 0.0
    with pytest.raises(ValueError, match="VSAParams.b_m must be a finite number >= 0"):
        VSAParams(b_m=-1e-3)
    assert VSAParams(theta1_0=-0.5).theta1_0 == -0.5
    with pytest.raises(ValueError, match="theta2_0"):
        VSAParams(theta2_0=float("inf"))


def test_perturbed_is_seeded_bounded_and_keeps_the_configuration():
    p = VSAParams()
    a, b = p.perturbed(np.random.default_rng(3), 0.2), p.perturbed(np.random.default_rng(3), 0.2)
    assert a == b != p
    ratio = a.as_vector() / p.as_vector()
    assert np.all((ratio >= 0.8) & (ratio <= 1.2))
    assert (a.g, a.delta0, a.theta1_0) == (p.g, p.delta0, p.theta1_0)
    assert np.count_nonzero(ratio != 1.0) == len(VSAParams.PHYSICAL)
    with pytest.raises(ValueError, match="rel"):
        p.perturbed(np.random.default_rng(0), 1.5)
    with pytest.raises(ValueError, match="unknown fields"):
        p.perturbed(np.random.default_rng(0), 0.1, names=("mass",))


def test_paper_constraints_and_their_rows():
    c = PAPER_CONSTRAINTS
    assert dict(c.state) == {"dzeta1": (-260.0, 260.0), "dtheta1": (-5.0, 5.0), "dtheta2": (-5.0, 5.0)}
    assert c.compression == (0.001, 0.035) and c.u_lower == (-3.1, -3.1, -1.2) and c.u_upper == (3.1, 3.1, 1.2)
    assert list(c.bounds()) == ["dzeta1", "dtheta1", "dtheta2", "delta1", "delta2"]
    assert list(Constraints(compression=None).bounds()) == ["dzeta1", "dtheta1", "dtheta2"]


def test_constraints_are_copied_read_only_hashable_and_picklable():
    given = {"dtheta1": (-2, 2)}
    c = Constraints(state=given)
    given["dtheta1"] = (-9.0, 9.0)
    assert dict(c.state) == {"dtheta1": (-2.0, 2.0)}
    with pytest.raises(TypeError):
        c.state["dtheta1"] = (-1.0, 1.0)
    assert hash(c) == hash(Constraints(state={"dtheta1": (-2.0, 2.0)}))
    assert pickle.loads(pickle.dumps(PAPER_CONSTRAINTS)) == PAPER_CONSTRAINTS


@pytest.mark.parametrize("kwargs, message", [
    (dict(u_upper=(np.inf, 3.1, 1.2)), "Constraints.u_upper must be finite"),
    (dict(u_lower=(-3.1, "x", -1.2)), "Constraints.u_lower must be an array of numbers"),
    (dict(u_lower=(-3.1, -3.1)), "Constraints.u_upper must have shape (2,)"),
    (dict(u_lower=(-3.1, 4.0, -1.2)), "need u_lower < u_upper"),
    (dict(compression=(0.035, 0.001)), "Constraints.compression: need lower < upper"),
    (dict(compression=0.01), "Constraints.compression must have shape (2,)"),
    (dict(state={"dtheta1": (np.nan, 1.0)}), "Constraints.state['dtheta1'] must be finite"),
    (dict(state=[("dtheta1", (-1.0, 1.0))]), "Constraints.state must be a mapping"),
])
def test_bad_constraints_are_refused_in_one_line_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        Constraints(**kwargs)
