"""Other robots for the same controller: what a user writes to apply SLMPC to their own system.

Book chapter: ``book/13_second_robot.ipynb``.

:class:`vsa.core.slmpc.SLMPC` needs only a :class:`vsa.core.model.SymbolicModel`: a SymPy
right-hand side, which states are outputs, which affine quantities are constrained, the input
bounds and the metadata (names, units, labels, encoders). :class:`VSAArmModel` is the robot of
chapter 13, a two-link arm in the vertical plane whose shoulder is the paper's VSA joint (two
nonlinear elastic elements, two motors) and whose elbow has a direct-drive motor, derived from
its Lagrangian with :mod:`vsa.core.lagrange` (:func:`arm_symbolic`). :class:`NoWheelVSAModel`
is the paper's robot without its reaction wheel (:func:`no_wheel_symbolic`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.checks import positive
from ..core.model import Encoder, NEEMixin, SymbolicModel, VSAModel
from ..core.params import PAPER_CONSTRAINTS, Constraints, ParameterVector, VSAParams
from .reference import Reference, piecewise_deg

#: LaTeX names of the arm's parameter symbols (:func:`arm_symbolic`).
_ARM_LATEX = {"m1": "m_1", "m2": "m_2", "L1": "L_1", "L2": "L_2", "Lc1": "L_{c1}", "Lc2": "L_{c2}",
              "J1": "J_1", "J2": "J_2", "b1": "b_1", "b2": "b_2", "rho": r"\rho", "rho_p": r"\rho_p",
              "alpha1": r"\alpha_1", "beta1": r"\beta_1", "alpha2": r"\alpha_2", "beta2": r"\beta_2",
              "J_m": "J_m", "b_m": "b_m", "K_m": "K_m", "k_e": "k_e", "g": "g", "delta0": r"\delta_0",
              "theta1_0": r"\theta_1^0", "theta2_0": r"\theta_2^0"}

_PAPER = VSAParams()


@dataclass(frozen=True)
class ArmParams(ParameterVector):
    """Physical parameters of the two-link arm with a VSA shoulder (:class:`VSAArmModel`), SI units.

    An illustrative robot of the paper's size, not a real rig. ``m1, m2`` masses of the links (kg;
    link 1 a 0.25 kg, 0.20 m aluminium bar carrying the 0.10 kg elbow motor at its end), ``L1``
    shoulder-to-elbow length, ``L2`` elbow-to-tip (for drawing only), ``Lc1`` shoulder to the
    centre of mass of link 1, ``Lc2`` elbow to that of link 2 (m); ``J1, J2`` inertias about the
    centres of mass (kg m^2; ``J2 = m2 L2^2 / 12``); ``b1, b2`` joint friction (N m s); ``k_e`` the
    elbow motor's torque constant (N m/A). The shoulder is the paper's VSA joint unchanged:
    ``rho, rho_p, alpha_i, beta_i, J_m, b_m, K_m, g, delta0, theta_i_0`` are
    :class:`~vsa.core.params.VSAParams`' defaults. Like the paper's link, the arm cannot be held
    everywhere: stretched horizontally it needs more torque than the springs give in their bounds.

    Examples
    --------
    >>> round(ArmParams().gravity_moment, 4)          # g (m1 Lc1 + m2 (L1 + Lc2)), N m
    0.8683
    >>> ArmParams(m2=0.0)
    Traceback (most recent call last):
    ...
    ValueError: ArmParams.m2 must be a positive finite number, got 0.0
    """

    m1: float = 0.35
    m2: float = 0.15
    L1: float = 0.20
    L2: float = 0.18
    Lc1: float = 0.1286
    Lc2: float = 0.09
    J1: float = 1.55e-3
    J2: float = 4.05e-4
    b1: float = 6.2e-3
    b2: float = 5.0e-3
    rho: float = _PAPER.rho
    rho_p: float = _PAPER.rho_p
    alpha1: float = _PAPER.alpha1
    beta1: float = _PAPER.beta1
    alpha2: float = _PAPER.alpha2
    beta2: float = _PAPER.beta2
    J_m: float = _PAPER.J_m
    b_m: float = _PAPER.b_m
    K_m: float = _PAPER.K_m
    k_e: float = 0.25
    g: float = _PAPER.g
    delta0: float = _PAPER.delta0
    theta1_0: float = _PAPER.theta1_0
    theta2_0: float = _PAPER.theta2_0

    #: The fields :meth:`perturbed` varies by default (not ``g`` and the initial configuration).
    PHYSICAL = ("m1", "m2", "L1", "L2", "Lc1", "Lc2", "J1", "J2", "b1", "b2", "rho", "rho_p", "alpha1",
                "beta1", "alpha2", "beta2", "J_m", "b_m", "K_m", "k_e")

    def __post_init__(self) -> None:
        self._check(("b1", "b2", "b_m"), ("theta1_0", "theta2_0"))

    @property
    def gravity_moment(self) -> float:
        """``g (m1 Lc1 + m2 (L1 + Lc2))`` (N m): the shoulder's gravity torque, arm stretched horizontally."""
        return self.g * (self.m1 * self.Lc1 + self.m2 * (self.L1 + self.Lc2))


@dataclass(frozen=True)
class ArmConstraints(Constraints):
    """The arm's constraint sets: :class:`~vsa.core.params.Constraints` with the arm's defaults.

    The paper's motor-speed bounds (±5 rad/s), the elbow's mechanical stops (``psi2`` within
    ±2.4 rad, ±137.5°), the paper's compression bounds (1 ... 35 mm) and currents
    ``[I1, I2, Ie]`` (A).

    Examples
    --------
    >>> c = ArmConstraints()
    >>> list(c.bounds()), c.state["psi2"], c.u_upper
    (['dtheta1', 'dtheta2', 'psi2', 'delta1', 'delta2'], (-2.4, 2.4), (3.1, 3.1, 1.5))
    """

    state: Mapping = field(default_factory=lambda: {
        "dtheta1": (-5.0, 5.0), "dtheta2": (-5.0, 5.0), "psi2": (-2.4, 2.4)})
    u_lower: tuple[float, ...] = (-3.1, -3.1, -1.5)
    u_upper: tuple[float, ...] = (3.1, 3.1, 1.5)


def arm_symbolic() -> dict:
    """The two-link arm with a VSA shoulder, derived from its Lagrangian (:mod:`vsa.core.lagrange`).

    Coordinates ``q = [psi1, psi2, theta1, theta2]``: the shoulder angle from the horizontal
    (hanging at ``-pi/2``), the elbow angle *relative to link 1* (0: stretched), the two shoulder
    motors. Energies: link 1 (centre of mass at ``Lc1`` along it, inertia ``J1``), link 2 (centre
    of mass ``Lc2`` beyond the elbow at ``L1``, absolute angle ``psi1 + psi2``), the motor rotors,
    gravity on both links; viscous friction on both joints and motors. Generalized forces by
    virtual work: the shoulder's two NEE tendons (tensions ``T_i`` resisting the compressions
    ``delta_i``, the paper's geometry), the motor torques ``K_m I_i`` on ``theta_i`` and the elbow
    motor's ``k_e I_e`` on ``psi2`` (mounted on link 1, it turns link 2 relative to it).

    Returns ``x = (psi1, dpsi1, psi2, dpsi2, theta1, theta2, dtheta1, dtheta2)``, ``u = (I1, I2,
    Ie)``, ``p`` (in the order of :class:`ArmParams`), ``F`` (8x1), ``output_index = (0, 1, 2,
    3)``, ``constraints`` (the compressions) and the derivation: ``q, dq, kinetic, potential,
    dissipation, Q_springs, Q_motors, eom, delta1, delta2, T1, T2``.
    """
    import sympy as sp

    from ..core.lagrange import (
        euler_lagrange,
        gravity_potential,
        planar_kinetic_energy,
        rayleigh_dissipation,
        virtual_work_forces,
    )

    x = sp.symbols("psi_1 dpsi_1 psi_2 dpsi_2 theta_1 theta_2 dtheta_1 dtheta_2", real=True)
    psi1, dpsi1, psi2, dpsi2, th1, th2, dth1, dth2 = x
    u = sp.symbols("I_1 I_2 I_e", real=True)
    I1, I2, Ie = u
    names = ArmParams.field_names()
    p = tuple(sp.Symbol(_ARM_LATEX[n], real=True) for n in names)
    P = dict(zip(names, p))
    q, dq = (psi1, psi2, th1, th2), (dpsi1, dpsi2, dth1, dth2)

    # Where the bodies are: link 1 along psi1, link 2 along psi1 + psi2 from the elbow
    e1 = sp.Matrix([sp.cos(psi1), sp.sin(psi1)])
    e2 = sp.Matrix([sp.cos(psi1 + psi2), sp.sin(psi1 + psi2)])
    c1 = P["Lc1"] * e1
    c2 = P["L1"] * e1 + P["Lc2"] * e2
    kinetic = (planar_kinetic_energy(P["m1"], P["J1"], c1, psi1, q, dq)
               + planar_kinetic_energy(P["m2"], P["J2"], c2, psi1 + psi2, q, dq)
               + sp.Rational(1, 2) * P["J_m"] * (dth1**2 + dth2**2))
    potential = gravity_potential(P["m1"], c1, P["g"]) + gravity_potential(P["m2"], c2, P["g"])
    dissipation = rayleigh_dissipation([P["b1"], P["b2"], P["b_m"], P["b_m"]], dq)

    # The shoulder's tendons: the paper's geometry and tension law (a slack tendon carries nothing)
    delta1 = P["delta0"] - P["rho"] * (psi1 + sp.pi / 2) + P["rho_p"] * (th1 - P["theta1_0"])
    delta2 = P["delta0"] + P["rho"] * (psi1 + sp.pi / 2) - P["rho_p"] * (th2 - P["theta2_0"])
    s1, s2 = sp.Max(delta1, 0), sp.Max(delta2, 0)
    T1 = P["alpha1"] * s1**2 + P["beta1"] * s1
    T2 = P["alpha2"] * s2**2 + P["beta2"] * s2
    Q_springs = virtual_work_forces([-T1, -T2], [delta1, delta2], q)
    Q_motors = virtual_work_forces([P["K_m"] * I1, P["K_m"] * I2, P["k_e"] * Ie], [th1, th2, psi2], q)

    eom = euler_lagrange(kinetic, potential, q, dq, Q_gen=Q_springs + Q_motors, damping=dissipation)
    acc = eom.accelerations()
    F = sp.Matrix([dpsi1, acc[0], dpsi2, acc[1], dth1, dth2, acc[2], acc[3]])
    return {"x": x, "u": u, "p": p, "F": F, "output_index": (0, 1, 2, 3),
            "constraints": [("delta1", delta1), ("delta2", delta2)],
            "q": q, "dq": dq, "kinetic": kinetic, "potential": potential, "dissipation": dissipation,
            "Q_springs": Q_springs, "Q_motors": Q_motors, "eom": eom,
            "delta1": delta1, "delta2": delta2, "T1": T1, "T2": T2}


def _inverse_tension(alpha: float, beta: float, T: float) -> float:
    """The compression at which ``alpha d^2 + beta d = T`` (``T >= 0``), m."""
    return (-beta + math.sqrt(beta * beta + 4.0 * alpha * T)) / (2.0 * alpha)


class VSAArmModel(NEEMixin, SymbolicModel):
    """A two-link arm in the vertical plane: VSA shoulder (two NEEs, two motors), direct-drive elbow.

    State ``x = [psi1, dpsi1, psi2, dpsi2, theta1, theta2, dtheta1, dtheta2]`` (rad, rad/s): the
    shoulder angle from the horizontal (hanging: ``-pi/2``), the elbow angle relative to link 1,
    the shoulder motors; input ``u = [I1, I2, Ie]`` (A); outputs both joints' angles and
    velocities; encoders on both joints and both motors. Derived by :func:`arm_symbolic`.

    Parameters
    ----------
    params : ArmParams, optional
    constraints : ArmConstraints, optional

    Examples
    --------
    >>> m = VSAArmModel()
    >>> x_eq, u_eq = m.equilibrium(np.deg2rad(-60.0), np.deg2rad(45.0))
    >>> bool(np.allclose(m.f(x_eq, u_eq), 0.0, atol=1e-10))
    True
    >>> m.state_constraints.names
    ('dtheta1', 'dtheta2', 'psi2', 'delta1', 'delta2')
    """

    state_names = ("psi1", "dpsi1", "psi2", "dpsi2", "theta1", "theta2", "dtheta1", "dtheta2")
    input_names = ("I1", "I2", "Ie")
    output_names = ("psi1", "dpsi1", "psi2", "dpsi2")
    state_units = ("rad", "rad/s", "rad", "rad/s", "rad", "rad", "rad/s", "rad/s")
    input_units = ("A", "A", "A")
    output_units = ("rad", "rad/s", "rad", "rad/s")
    state_labels = (r"$\psi_1$", r"$\dot\psi_1$", r"$\psi_2$", r"$\dot\psi_2$", r"$\theta_1$",
                    r"$\theta_2$", r"$\dot\theta_1$", r"$\dot\theta_2$")
    input_labels = (r"$I_1$", r"$I_2$", r"$I_e$")
    output_labels = (r"$\psi_1$", r"$\dot\psi_1$", r"$\psi_2$", r"$\dot\psi_2$")
    encoders = (Encoder("psi1", 0, 1), Encoder("psi2", 2, 3), Encoder("theta1", 4, 6),
                Encoder("theta2", 5, 7))

    def __init__(self, params: ArmParams | None = None, constraints: ArmConstraints | None = None) -> None:
        self.params = ArmParams() if params is None else params
        self.constraints = ArmConstraints() if constraints is None else constraints
        super().__init__(self.params.as_vector(), arm_symbolic, self.constraints.bounds(),
                         self.constraints.u_lower, self.constraints.u_upper)

    def gravity_torques(self, psi1: float, psi2: float) -> np.ndarray:
        """Gravity's generalized forces ``dV/dq`` on shoulder and elbow (N m), shape (2,): what is held.

        Examples
        --------
        >>> VSAArmModel().gravity_torques(-np.pi / 2, 0.0).round(12).tolist()     # hanging
        [0.0, 0.0]
        """
        p = self.params
        c1, c12 = math.cos(psi1), math.cos(psi1 + psi2)
        return np.array([p.g * ((p.m1 * p.Lc1 + p.m2 * p.L1) * c1 + p.m2 * p.Lc2 * c12),
                         p.g * p.m2 * p.Lc2 * c12])

    def equilibrium(self, psi1: float = -np.pi / 2, psi2: float = 0.0,
                    delta_min: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rest state (8,) holding the arm at ``(psi1, psi2)`` (rad), and the currents (3,) that hold it.

        The springs balance the shoulder's gravity torque, ``rho (T1 - T2) = dV/dpsi1``, the less
        loaded one at ``delta_min`` (m, default ``params.delta0``; larger: a stiffer shoulder); the
        elbow motor balances the elbow's, ``k_e Ie = dV/dpsi2``; the shoulder motors their tendons,
        ``K_m I1 = rho_p T1``, ``K_m I2 = -rho_p T2``. ``ValueError`` if the springs cannot hold the
        arm there inside the compression bounds, or a current or the elbow is outside its bounds.
        """
        p = self.params
        d_min = p.delta0 if delta_min is None else positive(delta_min, "delta_min", "m")
        tg, te = self.gravity_torques(psi1, psi2)
        T1_0, T2_0 = (float(self.nee_element_tension(i, d_min)) for i in (1, 2))
        if tg >= p.rho * (T1_0 - T2_0):                # spring 1 must pull harder
            d2, d1 = d_min, _inverse_tension(p.alpha1, p.beta1, tg / p.rho + T2_0)
        else:
            d1, d2 = d_min, _inverse_tension(p.alpha2, p.beta2, T1_0 - tg / p.rho)
        hi = self.constraints.compression[1] if self.constraints.compression else np.inf
        if max(d1, d2) > hi:
            raise ValueError(f"psi1={psi1:.4g} rad, psi2={psi2:.4g} rad: the springs cannot hold the "
                             f"arm there inside the compression bounds (gravity torque {tg:.3f} N m)")
        th1 = p.theta1_0 + (d1 - p.delta0 + p.rho * (psi1 + np.pi / 2)) / p.rho_p
        th2 = p.theta2_0 - (d2 - p.delta0 - p.rho * (psi1 + np.pi / 2)) / p.rho_p
        x = np.array([psi1, 0.0, psi2, 0.0, th1, th2, 0.0, 0.0])
        T1, T2 = self.tensions(x)
        u = np.array([p.rho_p * T1 / p.K_m, -p.rho_p * T2 / p.K_m, te / p.k_e])
        bad = [self.input_names[i] for i in range(3) if not self.u_lower[i] <= u[i] <= self.u_upper[i]]
        if bad:
            raise ValueError(f"psi1={psi1:.4g} rad, psi2={psi2:.4g} rad: holding needs {bad} outside "
                             f"the input bounds (u = {np.round(u, 4).tolist()} A)")
        lo, hi_e = self.constraints.state.get("psi2", (-np.inf, np.inf))
        if not lo <= psi2 <= hi_e:
            raise ValueError(f"psi2={psi2:.4g} rad is outside the elbow's stops ({lo}, {hi_e})")
        return x, u

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The arm hanging still, stretched (``psi1 = -pi/2``, ``psi2 = 0``), and the holding currents."""
        return self.equilibrium(-np.pi / 2, 0.0)

    def joint_positions(self, x: np.ndarray) -> np.ndarray:
        """``[shoulder, elbow, tip]`` as ``[x, y]`` (m, ``y`` up), shape (..., 3, 2), for states (..., 8).

        Examples
        --------
        >>> VSAArmModel().joint_positions(VSAArmModel().initial_state()[0]).round(3).tolist()
        [[0.0, 0.0], [0.0, -0.2], [0.0, -0.38]]
        """
        p = self.params
        x = np.asarray(x, dtype=float)
        a1, a12 = x[..., 0], x[..., 0] + x[..., 2]
        elbow = p.L1 * np.stack([np.cos(a1), np.sin(a1)], axis=-1)
        tip = elbow + p.L2 * np.stack([np.cos(a12), np.sin(a12)], axis=-1)
        return np.stack([np.zeros_like(elbow), elbow, tip], axis=-2) + 0.0


#: Segments of the arm's reference per joint (:func:`vsa.lab.reference.piecewise_deg`, smooth ramps).
ARM_SEGMENTS = {
    "psi1": ((0.0, "hold", -90.0), (0.5, "hold", -60.0), (2.5, "ramp", (-60.0, -110.0, 1.0)),
             (4.5, "hold", -100.0), (7.0, "hold", -90.0)),
    "psi2": ((0.0, "hold", 0.0), (0.5, "hold", 45.0), (2.5, "ramp", (45.0, -30.0, 1.0)),
             (4.5, "sine", (-30.0, 30.0, 0.5)), (7.0, "hold", 0.0)),
}


def arm_reference(Ts: float = 0.01, duration: float = 8.0) -> Reference:
    """The arm's reference ``[psi1, dpsi1, psi2, dpsi2]`` (rad, rad/s) of :data:`ARM_SEGMENTS`.

    Shoulder and elbow step together at 0.5 s (to -60°, +45°), move smoothly to (-110°, -30°) at
    2.5 s, the elbow swings ±30° at 0.5 Hz from 4.5 s, and both return to hanging at 7 s.

    Examples
    --------
    >>> ref = arm_reference()
    >>> ref.n, ref.r.shape[1], np.rad2deg(ref.r[-1, [0, 2]]).round(6).tolist()
    (801, 4, [-90.0, 0.0])
    """
    Ts, duration = positive(Ts, "Ts", "s"), positive(duration, "duration", "s")
    t = np.arange(int(round(duration / Ts)) + 1) * Ts
    q = np.deg2rad([piecewise_deg(t, ARM_SEGMENTS[j], ramp="smooth") for j in ("psi1", "psi2")])
    return Reference.from_positions(t, q, Ts)


def no_wheel_symbolic() -> dict:
    """The paper's link driven by the two NEEs and motors, no reaction wheel (its mass stays on the link).

    Returns ``x = (psi1, dpsi1, theta1, theta2, dtheta1, dtheta2)``, ``u = (I1, I2)``, ``p`` (in
    the order of :class:`~vsa.core.params.VSAParams`), ``F`` (6x1), ``output_index = (0, 1)``,
    ``constraints`` (the compressions), ``T1``, ``T2``.

    Examples
    --------
    >>> no_wheel_symbolic()["F"].shape
    (6, 1)
    """
    import sympy as sp

    psi, dpsi, th1, th2, dth1, dth2 = sp.symbols("psi_1 dpsi_1 theta_1 theta_2 dtheta_1 dtheta_2", real=True)
    I1, I2 = sp.symbols("I_1 I_2", real=True)
    names = VSAParams.field_names()
    p = sp.symbols(" ".join(names), real=True)
    P = dict(zip(names, p))
    d1 = P["delta0"] - P["rho"] * (psi + sp.pi / 2) + P["rho_p"] * (th1 - P["theta1_0"])
    d2 = P["delta0"] + P["rho"] * (psi + sp.pi / 2) - P["rho_p"] * (th2 - P["theta2_0"])
    T1 = P["alpha1"] * sp.Max(d1, 0)**2 + P["beta1"] * sp.Max(d1, 0)
    T2 = P["alpha2"] * sp.Max(d2, 0)**2 + P["beta2"] * sp.Max(d2, 0)
    J = P["m1_l"] * P["Lc1_l"]**2 + P["m1_w"] * P["Lc1_w"]**2 + P["J1_l"] + P["J1_w"]
    gravity = P["g"] * (P["m1_l"] * P["Lc1_l"] + P["m1_w"] * P["Lc1_w"]) * sp.cos(psi)
    F = sp.Matrix([
        dpsi,
        (P["rho"] * (T1 - T2) - P["b1_l"] * dpsi - gravity) / J,
        dth1,
        dth2,
        (P["K_m"] * I1 - P["b_m"] * dth1 - P["rho_p"] * T1) / P["J_m"],
        (P["K_m"] * I2 - P["b_m"] * dth2 + P["rho_p"] * T2) / P["J_m"],
    ])
    return {"x": (psi, dpsi, th1, th2, dth1, dth2), "u": (I1, I2), "p": p, "F": F, "output_index": (0, 1),
            "constraints": [("delta1", d1), ("delta2", d2)], "T1": T1, "T2": T2}


class NoWheelVSAModel(NEEMixin, SymbolicModel):
    """The paper's robot without its reaction wheel, for :class:`~vsa.core.slmpc.SLMPC`.

    State ``[psi1, dpsi1, theta1, theta2, dtheta1, dtheta2]`` (rad, rad/s), input ``[I1, I2]``
    (A), output ``[psi1, dpsi1]``; encoders on the link and the actuators. ``constraints``
    (default the paper's): the bounds of states this robot has, and of its two currents.

    Examples
    --------
    >>> m = NoWheelVSAModel()
    >>> x0, u0 = m.initial_state()
    >>> m.n_x, m.n_u, bool(np.allclose(m.f(x0, u0)[[0, 2, 3, 4, 5]], 0.0))
    (6, 2, True)
    """

    state_names = ("psi1", "dpsi1", "theta1", "theta2", "dtheta1", "dtheta2")
    input_names = ("I1", "I2")
    output_names = ("psi1", "dpsi1")
    state_units = ("rad", "rad/s", "rad", "rad", "rad/s", "rad/s")
    input_units = ("A", "A")
    output_units = ("rad", "rad/s")
    state_labels = (r"$\psi_1$", r"$\dot\psi_1$", r"$\theta_1$", r"$\theta_2$", r"$\dot\theta_1$",
                    r"$\dot\theta_2$")
    input_labels = (r"$I_1$", r"$I_2$")
    output_labels = (r"$\psi_1$", r"$\dot\psi_1$")
    encoders = (Encoder("psi1", 0, 1), Encoder("theta1", 2, 4), Encoder("theta2", 3, 5))

    def __init__(self, params: VSAParams | None = None, constraints: Constraints | None = None) -> None:
        self.params = VSAParams() if params is None else params
        self.constraints = c = PAPER_CONSTRAINTS if constraints is None else constraints
        bounds = {k: v for k, v in c.bounds().items() if k in self.state_names + ("delta1", "delta2")}
        cols = [VSAModel.input_names.index(n) for n in self.input_names]     # the currents it has
        super().__init__(self.params.as_vector(), no_wheel_symbolic, bounds,
                         [c.u_lower[i] for i in cols], [c.u_upper[i] for i in cols])

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Hanging at rest with the motors at ``theta_i^0`` (6,), and the currents holding them (2,)."""
        p = self.params
        x = np.array([-np.pi / 2, 0.0, p.theta1_0, p.theta2_0, 0.0, 0.0])
        T1, T2 = self.tensions(x)
        return x, np.array([p.rho_p * T1 / p.K_m, -p.rho_p * T2 / p.K_m])
