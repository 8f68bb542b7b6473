"""Physical parameters and constraint sets of the reaction-wheel VSA robot (paper Sec. III-A/B).

Book chapter: ``book/01_model.ipynb``.

The numbers are the paper's, in SI units. Three values the paper does not print -- the
initial compression ``delta0`` of the nonlinear elastic elements (NEEs) and the actuator
angles ``theta1_0``, ``theta2_0`` at that compression -- default to the values of the
authors' public MATLAB tutorial (ARMSLab/slmpc, 2018); chapter 9 lists every such choice.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np

from .checks import array, nonnegative, positive


class ParameterVector:
    """What every parameter dataclass shares: its fields as the parameter vector of the generated code."""

    def as_vector(self) -> np.ndarray:
        """All fields as a float array, in field order (the order of the model's parameter symbols)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Field names in order (matches :meth:`as_vector`)."""
        return tuple(f.name for f in fields(cls))

    def replace(self, **changes: float):
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)

    def perturbed(self, rng: np.random.Generator, rel: float = 0.2, names: tuple[str, ...] | None = None):
        """A copy with the fields ``names`` (default :attr:`PHYSICAL`) scaled by factors in ``[1-rel, 1+rel]``.

        Parameters
        ----------
        rng : numpy.random.Generator
            Seeded generator.
        rel : float
            Relative half-width of the uniform perturbation, ``0 <= rel < 1``.
        names : tuple of str, optional
            Fields to perturb.

        Examples
        --------
        >>> q = VSAParams().perturbed(np.random.default_rng(0), 0.1)
        >>> bool(0.9 <= q.m1_l / VSAParams().m1_l <= 1.1)
        True
        """
        if not 0.0 <= rel < 1.0:
            raise ValueError(f"rel must be in [0, 1), got {rel!r}")
        names = self.PHYSICAL if names is None else names
        unknown = sorted(set(names) - set(self.field_names()))
        if unknown:
            raise ValueError(f"names: unknown fields {unknown}")
        return self.replace(**{n: getattr(self, n) * rng.uniform(1 - rel, 1 + rel) for n in names})

    def _check(self, nonnegative_fields: tuple[str, ...], free_fields: tuple[str, ...] = ()) -> None:
        """Every field a finite float: > 0, or >= 0 for ``nonnegative_fields``, any sign for ``free_fields``."""
        for f in fields(self):
            v = getattr(self, f.name)
            where = f"{type(self).__name__}.{f.name}"
            if f.name in free_fields:
                v = float(array(v, (), where))
            elif f.name in nonnegative_fields:
                v = nonnegative(v, where)
            else:
                v = positive(v, where)
            object.__setattr__(self, f.name, v)


@dataclass(frozen=True)
class VSAParams(ParameterVector):
    """Physical parameters of the reaction-wheel VSA robot (paper Sec. III-A), SI units.

    ``m1_l, m1_w`` masses of link and wheel (kg); ``J1_l, J1_w`` their inertias about their
    centres of mass (kg m^2); ``Lc1_l, Lc1_w`` pivot-to-centre distances (m); ``b1_l, b1_w``
    viscous friction of link and wheel joint (N m s); ``rho, rho_p`` joint and actuator pulley
    radii (m); ``alpha_i, beta_i`` the NEE curves ``T_i = alpha_i delta_i^2 + beta_i delta_i``
    (N/m^2, N/m); ``k_w`` wheel-motor torque constant (N m/A); ``J_m, b_m, K_m`` actuator
    inertia, damping, torque constant, gearbox included; ``g`` (m/s^2). Not in the paper, from
    the authors' tutorial: ``delta0`` = 0.003 m initial compression, ``theta1_0, theta2_0`` =
    +-0.13636 rad the actuator angles there.

    Examples
    --------
    >>> round(VSAParams().M11, 5)
    0.02816
    >>> VSAParams(m1_l=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: VSAParams.m1_l must be a positive finite number, got -1.0
    """

    m1_l: float = 0.559
    m1_w: float = 0.277
    J1_l: float = 9.64e-3
    J1_w: float = 0.35e-3
    Lc1_l: float = 0.166
    Lc1_w: float = 0.100
    b1_l: float = 6.2e-3
    b1_w: float = 1.5e-4
    rho: float = 0.013
    rho_p: float = 0.022
    alpha1: float = 12400.0
    beta1: float = 1360.0
    alpha2: float = 13600.0
    beta2: float = 1350.0
    k_w: float = 0.131
    J_m: float = 1.39e-3
    b_m: float = 0.02
    K_m: float = 0.972
    g: float = 9.81
    delta0: float = 0.003
    theta1_0: float = 0.13636
    theta2_0: float = -0.13636

    #: The fields :meth:`perturbed` varies by default (not ``g`` and the initial configuration).
    PHYSICAL = ("m1_l", "m1_w", "J1_l", "J1_w", "Lc1_l", "Lc1_w", "b1_l", "b1_w", "rho", "rho_p",
                "alpha1", "beta1", "alpha2", "beta2", "k_w", "J_m", "b_m", "K_m")

    def __post_init__(self) -> None:
        self._check(("b1_l", "b1_w", "b_m"), ("theta1_0", "theta2_0"))

    @property
    def M11(self) -> float:
        """Link-side entry of the inertia matrix, ``m_l Lc_l^2 + m_w Lc_w^2 + J_l + J_w`` (kg m^2)."""
        return self.m1_l * self.Lc1_l**2 + self.m1_w * self.Lc1_w**2 + self.J1_l + self.J1_w

    @property
    def gravity_moment(self) -> float:
        """``g (m_l Lc_l + m_w Lc_w)`` (N m): the gravity torque with the link horizontal."""
        return self.g * (self.m1_l * self.Lc1_l + self.m1_w * self.Lc1_w)


class FrozenBounds(Mapping):
    """A read-only ``{name: (lower, upper)}`` mapping (the type of :attr:`Constraints.state`)."""

    def __init__(self, data: Mapping = ()) -> None:
        self._data = dict(data)

    def __getitem__(self, key: str) -> tuple[float, float]:
        return self._data[key]

    def __iter__(self):
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __hash__(self) -> int:
        return hash(tuple(self._data.items()))

    def __repr__(self) -> str:
        return repr(self._data)


def _pair(value, where: str) -> tuple[float, float]:
    lo, hi = array(value, (2,), where).tolist()
    if not lo < hi:
        raise ValueError(f"{where}: need lower < upper, got ({lo}, {hi})")
    return lo, hi


@dataclass(frozen=True)
class Constraints:
    """Box constraints on states, spring compressions and inputs (paper Sec. III-B, the sets X and U).

    Parameters
    ----------
    state : mapping of str to (float, float)
        Bounds ``(lower, upper)`` on named states (rad, rad/s); the model checks the names.
    compression : (float, float) or None
        Bounds on both NEE compressions ``delta_1, delta_2`` (m); ``None``: unconstrained.
    u_lower, u_upper : tuple of float
        Input bounds (A), one per input.

    Examples
    --------
    >>> PAPER_CONSTRAINTS.u_upper
    (3.1, 3.1, 1.2)
    >>> Constraints(u_upper=(float("inf"), 3.1, 1.2))
    Traceback (most recent call last):
    ...
    ValueError: Constraints.u_upper must be finite
    """

    state: Mapping = field(default_factory=lambda: {
        "dzeta1": (-260.0, 260.0), "dtheta1": (-5.0, 5.0), "dtheta2": (-5.0, 5.0)})
    compression: tuple[float, float] | None = (0.001, 0.035)
    u_lower: tuple[float, ...] = (-3.1, -3.1, -1.2)
    u_upper: tuple[float, ...] = (3.1, 3.1, 1.2)

    def __post_init__(self) -> None:
        if not isinstance(self.state, Mapping):
            raise ValueError(f"Constraints.state must be a mapping {{name: (lower, upper)}}, got {self.state!r}")
        set_ = object.__setattr__
        set_(self, "state", FrozenBounds({k: _pair(v, f"Constraints.state[{k!r}]") for k, v in self.state.items()}))
        if self.compression is not None:
            set_(self, "compression", _pair(self.compression, "Constraints.compression"))
        n = len(np.atleast_1d(self.u_lower))
        lo = array(self.u_lower, (n,), "Constraints.u_lower")
        hi = array(self.u_upper, (n,), "Constraints.u_upper")
        if not np.all(lo < hi):
            raise ValueError(f"Constraints: need u_lower < u_upper, got {lo.tolist()}, {hi.tolist()}")
        set_(self, "u_lower", tuple(lo.tolist()))
        set_(self, "u_upper", tuple(hi.tolist()))

    def bounds(self) -> dict[str, tuple[float, float]]:
        """Every bounded quantity by name: the states, then ``delta1``, ``delta2`` (the model's rows)."""
        out = dict(self.state)
        if self.compression is not None:
            out.update(delta1=self.compression, delta2=self.compression)
        return out


#: The constraint sets X and U of the paper's experiment (Sec. III-B).
PAPER_CONSTRAINTS = Constraints()
