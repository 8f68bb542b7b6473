"""Equations of motion from a Lagrangian in SymPy (``M(q) q'' + h(q, q') = Q``), and the VSA robot's.

Book chapter: ``book/01_model.ipynb`` (and ``book/13_second_robot.ipynb`` for a robot of your own).

A mechanism with coordinates ``q`` and velocities ``q'`` is described by its kinetic energy
``T(q, q')`` (quadratic in ``q'``), its potential energy ``V(q)``, a Rayleigh dissipation function
``D(q')`` for viscous friction and the generalized forces ``Q`` of everything else (motor torques,
tendon forces), found by virtual work. The Euler-Lagrange equations

    d/dt (dL/dq') - dL/dq + dD/dq' = Q,        L = T - V,

are :func:`euler_lagrange`; :func:`planar_kinetic_energy`, :func:`gravity_potential`,
:func:`rayleigh_dissipation` and :func:`virtual_work_forces` write ``T``, ``V``, ``D`` and ``Q``
of bodies moving in a plane. :func:`vsa_lagrangian` derives the paper's robot from its energies
in the symbols of :func:`vsa.core.model.vsa_symbolic`, so that the printed eqs. (23)-(25) become
a *check* of the derivation instead of its input (``tests/test_lagrange.py``).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import sympy as sp


def _block_inverse(M: sp.Matrix) -> sp.Matrix:
    """Inverse of a symmetric matrix, block by block of its sparsity pattern (shorter expressions)."""
    n = M.shape[0]
    seen: set[int] = set()
    inv = sp.zeros(n, n)
    for start in range(n):
        if start in seen:
            continue
        block, todo = [], [start]
        while todo:                                   # connected component of the nonzero pattern
            i = todo.pop()
            if i in seen:
                continue
            seen.add(i)
            block.append(i)
            todo.extend(j for j in range(n) if j not in seen and (M[i, j] != 0 or M[j, i] != 0))
        block.sort()
        sub = M.extract(block, block)
        sub_inv = sub.inv(method="ADJ") if len(block) <= 3 else sub.inv()
        for a, i in enumerate(block):
            for b, j in enumerate(block):
                inv[i, j] = sub_inv[a, b]
    return inv


class EquationsOfMotion(NamedTuple):
    """``M(q) q'' + h(q, q') = Q`` (from :func:`euler_lagrange`).

    ``M`` (n, n) the mass matrix ``d^2 T / dq'^2``; ``h`` (n, 1) Coriolis, centrifugal, gravity
    ``dV/dq`` and friction ``dD/dq'``; ``Q`` (n, 1) the generalized forces; ``q``, ``dq`` the
    coordinates and velocities.

    Examples
    --------
    >>> th, w, m, l, g = sp.symbols("theta omega m l g", positive=True)
    >>> euler_lagrange(m * l**2 * w**2 / 2, -m * g * l * sp.cos(th), [th], [w]).accelerations()
    Matrix([[-g*sin(theta)/l]])
    """

    M: sp.Matrix
    h: sp.Matrix
    Q: sp.Matrix
    q: tuple
    dq: tuple

    def accelerations(self) -> sp.Matrix:
        """``q'' = M^{-1} (Q - h)`` (n, 1), the inverse taken block by block of the sparsity of ``M``."""
        return _block_inverse(self.M) * (self.Q - self.h)


def _tidy(expr: sp.Expr) -> sp.Expr:
    """Expand, then simplify the trigonometric terms (``sin a cos(a + b) - ...`` -> ``-sin b``)."""
    return sp.trigsimp(sp.expand_trig(sp.expand(expr)))


def euler_lagrange(T: Any, V: Any, q: Sequence[sp.Symbol], dq: Sequence[sp.Symbol],
                   Q_gen: Sequence[Any] | None = None, damping: Any = None,
                   simplify: bool = True) -> EquationsOfMotion:
    """Euler-Lagrange equations ``d/dt(dL/dq') - dL/dq + dD/dq' = Q`` as ``M q'' + h = Q``.

    With ``L = T - V`` and ``T`` quadratic in the velocities, ``d/dt(dL/dq')`` is
    ``M q'' + (d^2 L / dq' dq) q'`` with ``M = d^2 T / dq'^2``; that second term, ``-dL/dq`` and
    ``dD/dq'`` make up ``h``.

    Parameters
    ----------
    T, V : sympy.Expr
        Kinetic energy ``T(q, q')`` (quadratic in ``dq``) and potential energy ``V(q)`` (J).
    q, dq : sequence of sympy.Symbol
        Coordinates (rad or m) and their velocities, in the same order.
    Q_gen : sequence of n sympy.Expr, optional
        Generalized forces (:func:`virtual_work_forces`); default zero.
    damping : sympy.Expr, optional
        Rayleigh dissipation function ``D(q')`` (:func:`rayleigh_dissipation`).
    simplify : bool
        Tidy ``M`` and ``h`` with ``sympy.trigsimp`` (about a second for a two-link arm).

    Examples
    --------
    A cart (mass m, position s) pulled by a force f against viscous friction b:

    >>> s, v, m, b, f = sp.symbols("s v m b f")
    >>> eom = euler_lagrange(m * v**2 / 2, 0, [s], [v], Q_gen=[f], damping=b * v**2 / 2)
    >>> eom.M, eom.h, eom.Q
    (Matrix([[m]]), Matrix([[b*v]]), Matrix([[f]]))
    """
    q, dq = list(q), list(dq)
    if len(q) != len(dq):
        raise ValueError(f"q and dq must have the same length, got {len(q)} and {len(dq)}")
    T, V = sp.sympify(T), sp.sympify(V)
    D = sp.Integer(0) if damping is None else sp.sympify(damping)
    if any(V.has(v) for v in dq):
        raise ValueError("V must not depend on the velocities dq")
    M = sp.hessian(T, dq)
    if simplify:
        M = M.applyfunc(_tidy)
    if any(M.has(v) for v in dq):
        raise ValueError("T must be quadratic in the velocities dq (its Hessian depends on them)")
    n, L = len(q), T - V
    dL_ddq = [sp.diff(L, v) for v in dq]
    h = sp.Matrix([sum((sp.diff(dL_ddq[i], q[j]) * dq[j] for j in range(n)), sp.Integer(0))
                   - sp.diff(L, q[i]) + sp.diff(D, dq[i]) for i in range(n)])
    Q = sp.zeros(n, 1) if Q_gen is None else sp.Matrix(Q_gen)
    if Q.shape != (n, 1):
        raise ValueError(f"Q_gen must have {n} entries (one per coordinate), got shape {Q.shape}")
    return EquationsOfMotion(M=M, h=h.applyfunc(_tidy if simplify else sp.expand), Q=Q, q=tuple(q),
                             dq=tuple(dq))


def planar_kinetic_energy(m: Any, J: Any, position: Sequence[Any], angle: Any,
                          q: Sequence[sp.Symbol], dq: Sequence[sp.Symbol]) -> sp.Expr:
    """Kinetic energy ``m |v_c|^2 / 2 + J omega^2 / 2`` (J) of a rigid body in the plane.

    ``m`` (kg) and ``J`` (kg m^2, about the centre of mass) of a body whose centre of mass is at
    ``position = [x, y]`` (m) and whose absolute orientation is ``angle`` (rad), both functions of
    ``q``: ``v_c = (d position / dq) q'``, ``omega = (d angle / dq) q'``.

    Examples
    --------
    A point mass on a massless rod of length l turning about the origin:

    >>> th, w, m, l = sp.symbols("theta omega m l", positive=True)
    >>> sp.simplify(planar_kinetic_energy(m, 0, [l * sp.cos(th), l * sp.sin(th)], th, [th], [w]))
    l**2*m*omega**2/2
    """
    v = sp.Matrix(position).jacobian(list(q)) * sp.Matrix(dq)
    omega = (sp.Matrix([angle]).jacobian(list(q)) * sp.Matrix(dq))[0]
    half = sp.Rational(1, 2)
    return half * sp.sympify(m) * (v.T * v)[0] + half * sp.sympify(J) * omega**2


def gravity_potential(m: Any, position: Sequence[Any], g: Any) -> sp.Expr:
    """``m g y`` (J) of a mass ``m`` (kg) at ``position = [x, y]`` (m, ``y`` up), gravity ``g`` (m/s^2).

    Examples
    --------
    >>> th, m, l, g = sp.symbols("theta m l g")
    >>> gravity_potential(m, [l * sp.cos(th), l * sp.sin(th)], g)
    g*l*m*sin(theta)
    """
    return sp.sympify(m) * sp.sympify(g) * sp.Matrix(position)[1]


def rayleigh_dissipation(coefficients: Sequence[Any], velocities: Sequence[Any]) -> sp.Expr:
    """``D = sum_i b_i v_i^2 / 2`` of viscous friction ``b_i`` on velocities ``v_i`` (linear in ``q'``).

    Examples
    --------
    >>> b, w = sp.symbols("b omega")
    >>> rayleigh_dissipation([b], [w])
    b*omega**2/2
    """
    if len(coefficients) != len(velocities):
        raise ValueError(f"coefficients and velocities must have the same length, got {len(coefficients)} "
                         f"and {len(velocities)}")
    half = sp.Rational(1, 2)
    return sum((half * sp.sympify(b) * sp.sympify(v)**2 for b, v in zip(coefficients, velocities)),
               sp.Integer(0))


def virtual_work_forces(forces: Sequence[Any], displacements: Sequence[Any],
                        q: Sequence[sp.Symbol]) -> sp.Matrix:
    """Generalized forces ``Q_i = sum_j f_j ds_j/dq_i`` (n, 1) of forces ``f_j`` along ``s_j(q)``.

    A motor torque ``K I`` on its rotor angle ``theta`` gives ``Q_theta = K I``; a spring of tension
    ``T`` resists its compression ``delta(q)``: it is the force ``-T`` along ``delta``.

    Examples
    --------
    A tendon wound on a pulley of radius r, compressing a spring by ``r phi``, tension T:

    >>> phi, r, T = sp.symbols("phi r T")
    >>> virtual_work_forces([-T], [r * phi], [phi])
    Matrix([[-T*r]])
    """
    if len(forces) != len(displacements):
        raise ValueError(f"forces and displacements must have the same length, got {len(forces)} and "
                         f"{len(displacements)}")
    if not len(forces):
        return sp.zeros(len(q), 1)
    return sp.Matrix(list(displacements)).jacobian(list(q)).T * sp.Matrix(list(forces))


def vsa_lagrangian() -> dict:
    """The reaction-wheel VSA robot derived from its Lagrangian, in the symbols of eqs. (23)-(25).

    Coordinates ``q = [psi1, zeta1, theta1, theta2]``: the link angle from the horizontal (hanging
    at ``-pi/2``), the wheel angle *relative to the link*, the two motor angles. Energies: the link
    (centre of mass at ``Lc1_l`` along it, inertia ``J1_l``), the wheel (centre at ``Lc1_w``,
    inertia ``J1_w``, absolute angle ``psi1 + zeta1``), the motor rotors ``J_m theta_i'^2 / 2``,
    gravity on link and wheel; viscous friction ``b1_l``, ``b1_w`` (on ``zeta1'``), ``b_m``.
    Generalized forces by virtual work: ``k_w I_w`` along ``zeta1``, ``K_m I_i`` along
    ``theta_i``, and each NEE's tension ``T_i`` resisting its compression ``delta_i(q)``.
    ``zeta1`` appears in no energy (cyclic), so the state keeps only ``zeta1'``.

    Returns ``q, dq, ddq`` (``zeta1`` and the accelerations are new symbols), ``x, u, p`` (those of
    :func:`~vsa.core.model.vsa_symbolic`), ``kinetic, potential, dissipation``, ``delta1, delta2,
    T1, T2``, ``Q_springs, Q_motors``, ``eom`` (:class:`EquationsOfMotion`) and ``F`` (7x1, ``x'``
    in the model's state order).

    Examples
    --------
    >>> d = vsa_lagrangian()
    >>> d["eom"].M.shape, d["F"].shape
    ((4, 4), (7, 1))
    """
    from .model import vsa_symbolic
    from .params import VSAParams

    sym = vsa_symbolic()
    x, u, p = tuple(sym["x"]), tuple(sym["u"]), tuple(sym["p"])
    P = dict(zip(VSAParams.field_names(), p))
    psi1, dpsi1, dzeta1, th1, th2, dth1, dth2 = x
    I1, I2, Iw = u
    zeta1 = sp.Symbol("zeta_1", real=True)
    q, dq = (psi1, zeta1, th1, th2), (dpsi1, dzeta1, dth1, dth2)
    ddq = sp.symbols("ddpsi_1 ddzeta_1 ddtheta_1 ddtheta_2", real=True)

    along_link = sp.Matrix([sp.cos(psi1), sp.sin(psi1)])
    p_link, p_wheel = P["Lc1_l"] * along_link, P["Lc1_w"] * along_link
    kinetic = (planar_kinetic_energy(P["m1_l"], P["J1_l"], p_link, psi1, q, dq)
               + planar_kinetic_energy(P["m1_w"], P["J1_w"], p_wheel, psi1 + zeta1, q, dq)
               + sp.Rational(1, 2) * P["J_m"] * (dth1**2 + dth2**2))
    potential = gravity_potential(P["m1_l"], p_link, P["g"]) + gravity_potential(P["m1_w"], p_wheel, P["g"])
    dissipation = rayleigh_dissipation([P["b1_l"], P["b1_w"], P["b_m"], P["b_m"]], dq)

    # Tendons: compressions from the pulley geometry, tensions from the NEE law (slack: none)
    delta1 = P["delta0"] - P["rho"] * (psi1 + sp.pi / 2) + P["rho_p"] * (th1 - P["theta1_0"])
    delta2 = P["delta0"] + P["rho"] * (psi1 + sp.pi / 2) - P["rho_p"] * (th2 - P["theta2_0"])
    c1, c2 = sp.Max(delta1, 0), sp.Max(delta2, 0)
    T1 = P["alpha1"] * c1**2 + P["beta1"] * c1
    T2 = P["alpha2"] * c2**2 + P["beta2"] * c2
    Q_springs = virtual_work_forces([-T1, -T2], [delta1, delta2], q)
    Q_motors = virtual_work_forces([P["k_w"] * Iw, P["K_m"] * I1, P["K_m"] * I2], [zeta1, th1, th2], q)

    eom = euler_lagrange(kinetic, potential, q, dq, Q_gen=Q_springs + Q_motors, damping=dissipation)
    acc = eom.accelerations()
    F = sp.Matrix([dpsi1, acc[0], acc[1], dth1, dth2, acc[2], acc[3]])
    return {"q": q, "dq": dq, "ddq": ddq, "x": x, "u": u, "p": p, "kinetic": kinetic,
            "potential": potential, "dissipation": dissipation, "delta1": delta1, "delta2": delta2,
            "T1": T1, "T2": T2, "Q_springs": Q_springs, "Q_motors": Q_motors, "eom": eom, "F": F}
