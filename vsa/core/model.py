"""Nonlinear state-space models derived in SymPy: the reaction-wheel VSA robot of eqs. (23)-(25).

Book chapter: ``book/01_model.ipynb`` (``book/02_linearization.ipynb`` for the Jacobians).

:class:`SymbolicModel` turns a SymPy right-hand side ``F(x, u; p)`` (eq. 1), an output
selection and affine constraint expressions into numeric functions, generated once per
model class and process with ``sympy.lambdify`` (common subexpressions eliminated). The
parameters are *arguments* of the generated functions, so a perturbed plant
(:meth:`SymbolicModel.with_params`) needs no new code. Every model carries its metadata:
names, units and plot labels of states, inputs and outputs, and the :class:`Encoder`
channels a rig measures.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .checks import array
from .params import PAPER_CONSTRAINTS, Constraints, VSAParams


@dataclass(frozen=True)
class Encoder:
    """One measured angle: its name, its index in the state (``None`` if not a state), its velocity's index."""

    name: str
    angle_index: int | None
    velocity_index: int


@dataclass(frozen=True)
class StateConstraintRows:
    """Affine state constraints ``lower <= V x + c <= upper``, one row per constrained quantity.

    Examples
    --------
    >>> rows = StateConstraintRows(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), ("a", "b"))
    >>> rows.violation(np.array([0.5, 3.0])).tolist()
    [0.0, 2.0]
    """

    V: np.ndarray
    c: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    names: tuple[str, ...]

    @property
    def n_c(self) -> int:
        """Number of constrained quantities."""
        return len(self.names)

    def values(self, x: np.ndarray) -> np.ndarray:
        """``V x + c`` for states ``x`` of shape (..., n_x)."""
        return np.asarray(x) @ self.V.T + self.c

    def violation(self, x: np.ndarray) -> np.ndarray:
        """``max(0, lower - v, v - upper)`` per row, for ``v = V x + c`` (0 where the row holds)."""
        v = self.values(x)
        return np.maximum(0.0, np.maximum(self.lower - v, v - self.upper))


def _heaviside(v: float, _h0: float | None = None) -> float:
    """SymPy's derivative of ``Max(x, 0)``; 0 at the kink (a tendon at zero compression is slack)."""
    return 1.0 if v > 0 else 0.0


@functools.cache
def _compile(builder: Callable[[], dict]) -> dict:
    """The builder's SymPy objects, the Jacobians and the numeric functions (once per builder)."""
    import sympy as sp

    sym = dict(builder())
    x, u, p, F = list(sym["x"]), list(sym["u"]), list(sym["p"]), sym["F"]
    sym["A"], sym["B"] = F.jacobian(x), F.jacobian(u)
    mods = [{"Heaviside": _heaviside, "Max": max, "Min": min}, "math"]
    num = {"f": sp.lambdify([x, u, p], list(F), modules=mods, cse=True),
           "lin": sp.lambdify([x, u, p], list(F) + list(sym["A"]) + list(sym["B"]), modules=mods, cse=True)}
    exprs = sp.Matrix([e for _, e in sym.get("constraints", [])])
    if exprs.shape[0]:
        V = exprs.jacobian(x)
        if any(v.has(*x) for v in V):
            raise ValueError(f"{builder.__name__}: constraint expressions must be affine in the state")
        num["V"] = sp.lambdify([p], list(V), modules="math")
        num["c"] = sp.lambdify([p], list(exprs.subs({xi: 0 for xi in x})), modules="math")
    return {"sym": sym, "num": num, "n_x": len(x), "n_u": len(u),
            "names": tuple(n for n, _ in sym.get("constraints", []))}


class SymbolicModel:
    """A nonlinear model ``xdot = F(x, u; p)``, ``y = C x + D u`` generated from SymPy.

    A subclass declares a ``builder`` (a module-level function returning the SymPy objects
    ``x``, ``u``, ``p`` (symbol tuples), ``F`` (column Matrix), ``output_index`` (the states
    that are outputs) and optionally ``constraints``, a list of ``(name, expr)`` affine in
    ``x``) and its metadata as class attributes: ``state_names``, ``input_names``,
    ``output_names``, the matching ``*_units`` and ``*_labels`` (mathtext), and ``encoders``.

    Parameters
    ----------
    params_vector : ndarray, shape (n_p,)
        Values of the symbols ``p``.
    builder : callable
        The symbolic description (see above).
    bounds : dict
        ``{name: (lower, upper)}`` for states or the builder's constraint expressions.
    u_lower, u_upper : sequence of float, length n_u
        Input bounds.
    """

    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    output_units: tuple[str, ...] = ()
    state_labels: tuple[str, ...] = ()
    input_labels: tuple[str, ...] = ()
    output_labels: tuple[str, ...] = ()
    encoders: tuple[Encoder, ...] = ()

    def __init__(self, params_vector: np.ndarray, builder: Callable[[], dict], bounds: dict,
                 u_lower, u_upper) -> None:
        self._builder = builder
        c = _compile(builder)
        self.n_x, self.n_u = c["n_x"], c["n_u"]
        idx = list(c["sym"]["output_index"])
        self.n_y = len(idx)
        self.C = np.zeros((self.n_y, self.n_x))
        self.C[np.arange(self.n_y), idx] = 1.0
        self.D = np.zeros((self.n_y, self.n_u))
        self.u_lower = array(u_lower, (self.n_u,), "u_lower")
        self.u_upper = array(u_upper, (self.n_u,), "u_upper")
        unknown = sorted(set(bounds) - set(self.state_names) - set(c["names"]))
        if unknown:
            raise ValueError(f"constraints: unknown quantities {unknown}; the states are {self.state_names}")
        self._bounds = dict(bounds)
        self._set_params(array(params_vector, (len(c["sym"]["p"]),), "params_vector"))

    def _set_params(self, p: np.ndarray) -> None:
        c = _compile(self._builder)
        self._p, self._plist = p, p.tolist()
        n_e = len(c["names"])
        self._expr_V = np.array(c["num"]["V"](self._plist)).reshape(n_e, self.n_x) if n_e else np.zeros((0, self.n_x))
        self._expr_c = np.array(c["num"]["c"](self._plist), dtype=float).reshape(n_e) if n_e else np.zeros(0)
        names, V, off, lo, hi = [], [], [], [], []
        for name, (low, high) in self._bounds.items():
            if name in self.state_names:
                V.append(np.eye(self.n_x)[self.state_names.index(name)])
                off.append(0.0)
            else:
                j = c["names"].index(name)
                V.append(self._expr_V[j])
                off.append(self._expr_c[j])
            names.append(name)
            lo.append(low)
            hi.append(high)
        self.state_constraints = StateConstraintRows(
            np.array(V, float).reshape(len(names), self.n_x), np.array(off, float),
            np.array(lo, float), np.array(hi, float), tuple(names))

    def with_params(self, params_vector: np.ndarray) -> SymbolicModel:
        """The same model with other parameter values (no new code generation)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new._set_params(array(params_vector, self._p.shape, "params_vector"))
        return new

    # --- metadata ----------------------------------------------------------------------
    @classmethod
    def state_index(cls, name: str) -> int:
        """Index of the state called ``name``."""
        return cls.state_names.index(name)

    @classmethod
    def input_index(cls, name: str) -> int:
        """Index of the input called ``name``."""
        return cls.input_names.index(name)

    # --- the symbolic objects, for the book --------------------------------------------
    @property
    def symbols(self) -> dict:
        """What the builder returned, plus the symbolic Jacobians ``A`` and ``B``."""
        return _compile(self._builder)["sym"]

    @property
    def x_sym(self):
        """State symbols (column Matrix)."""
        import sympy as sp
        return sp.Matrix(self.symbols["x"])

    @property
    def u_sym(self):
        """Input symbols (column Matrix)."""
        import sympy as sp
        return sp.Matrix(self.symbols["u"])

    @property
    def p_sym(self) -> tuple:
        """Parameter symbols, in the order of the parameter vector."""
        return tuple(self.symbols["p"])

    @property
    def F_sym(self):
        """Right-hand side ``F(x, u; p)`` of eq. (1) / (25)."""
        return self.symbols["F"]

    @property
    def A_sym(self):
        """Symbolic Jacobian ``dF/dx`` (eq. 2)."""
        return self.symbols["A"]

    @property
    def B_sym(self):
        """Symbolic Jacobian ``dF/du`` (eq. 2)."""
        return self.symbols["B"]

    def params_subs(self) -> dict:
        """``{parameter symbol: value}``."""
        return dict(zip(self.symbols["p"], self._plist))

    # --- numeric functions -------------------------------------------------------------
    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State derivative ``F(x, u)`` (eq. 1), shape (n_x,)."""
        return np.array(_compile(self._builder)["num"]["f"](np.asarray(x, float).tolist(),
                                                            np.asarray(u, float).tolist(), self._plist))

    def linearization(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``F(x, u)`` (n_x,), ``A_c = dF/dx`` (n_x, n_x) and ``B_c = dF/du`` (n_x, n_u), one generated call."""
        flat = np.array(_compile(self._builder)["num"]["lin"](np.asarray(x, float).tolist(),
                                                              np.asarray(u, float).tolist(), self._plist))
        n, nn = self.n_x, self.n_x * self.n_x
        return flat[:n], flat[n:n + nn].reshape(n, n), flat[n + nn:].reshape(n, self.n_u)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``A_c`` and ``B_c`` (eq. 2) at ``(x, u)``."""
        return self.linearization(x, u)[1:]

    def output(self, x: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """``y = C x + D u`` for states of shape (..., n_x)."""
        y = np.asarray(x) @ self.C.T
        return y if u is None else y + np.asarray(u) @ self.D.T

    def constraint_expressions(self, x: np.ndarray) -> np.ndarray:
        """The builder's affine constraint expressions (e.g. the compressions), shape (..., n_e)."""
        return np.asarray(x, dtype=float) @ self._expr_V.T + self._expr_c


# --------------------------------------------------------------------------------------
# The nonlinear elastic elements, shared by the robots driven through them
# --------------------------------------------------------------------------------------
class NEEMixin:
    """Tension and stiffness of the two NEEs, for a robot with ``params`` (VSAParams) and ``delta1, delta2`` rows.

    A tendon only pushes: ``T_i = alpha_i d^2 + beta_i d`` for a compressed element (``d > 0``),
    zero for a slack one.
    """

    params: VSAParams
    constraints: Constraints

    def with_params(self, params: VSAParams):
        """The same model with other physical parameters (no new code generation)."""
        new = SymbolicModel.with_params(self, params.as_vector())
        new.params = params
        return new

    def compressions(self, x: np.ndarray) -> np.ndarray:
        """NEE compressions ``[delta1, delta2]`` (m), shape (..., 2)."""
        names = _compile(self._builder)["names"]
        return self.constraint_expressions(x)[..., [names.index("delta1"), names.index("delta2")]]

    def _curve(self, element: int) -> tuple[float, float]:
        p = self.params
        return (p.alpha1, p.beta1) if element == 1 else (p.alpha2, p.beta2)

    def nee_element_tension(self, element: int, delta) -> np.ndarray:
        """Tension of NEE ``element`` (1 or 2) at compressions ``delta`` (m), N (0 when slack).

        Examples
        --------
        >>> VSAModel().nee_element_tension(1, [0.0, 0.01]).tolist()    # 12400 * 1e-4 + 1360 * 0.01
        [0.0, 14.84]
        """
        alpha, beta = self._curve(element)
        d = np.maximum(np.asarray(delta, dtype=float), 0.0)
        return alpha * d**2 + beta * d

    def nee_element_stiffness(self, element: int, delta) -> np.ndarray:
        """Stiffness ``dT/d delta`` of NEE ``element`` at ``delta`` (m), N/m (0 when slack)."""
        alpha, beta = self._curve(element)
        d = np.asarray(delta, dtype=float)
        return np.where(d > 0, 2 * alpha * d + beta, 0.0)

    def nee_tension(self, delta) -> np.ndarray:
        """Tensions ``[T1, T2]`` (N) at compressions ``[delta1, delta2]`` of shape (..., 2)."""
        d = np.asarray(delta, dtype=float)
        return np.stack([self.nee_element_tension(1, d[..., 0]), self.nee_element_tension(2, d[..., 1])], -1)

    def nee_stiffness(self, delta) -> np.ndarray:
        """Stiffnesses ``[dT1/dd1, dT2/dd2]`` (N/m) at compressions of shape (..., 2)."""
        d = np.asarray(delta, dtype=float)
        return np.stack([self.nee_element_stiffness(1, d[..., 0]), self.nee_element_stiffness(2, d[..., 1])], -1)

    def tensions(self, x: np.ndarray) -> np.ndarray:
        """Tendon tensions ``[T1, T2]`` (N) in states ``x`` (..., n_x)."""
        return self.nee_tension(self.compressions(x))

    def joint_stiffness(self, x: np.ndarray) -> np.ndarray:
        """Link-joint stiffness ``rho^2 (dT1/dd1 + dT2/dd2)`` (N m/rad) in states ``x``."""
        return self.params.rho**2 * self.nee_stiffness(self.compressions(x)).sum(axis=-1)

    def max_holding_torque(self) -> float:
        """Largest spring torque ``rho (T1 - T2)`` inside the compression bounds (N m)."""
        lo, hi = self.constraints.compression or (0.0, np.inf)
        return float(self.params.rho * (self.nee_element_tension(1, hi) - self.nee_element_tension(2, lo)))


# --------------------------------------------------------------------------------------
# The paper's robot
# --------------------------------------------------------------------------------------
#: LaTeX names of the parameter symbols, in the field order of :class:`VSAParams`.
PARAM_LATEX = {"m1_l": "m_1^l", "m1_w": "m_1^w", "J1_l": "J_1^l", "J1_w": "J_1^w", "Lc1_l": "L_{c1}^l",
               "Lc1_w": "L_{c1}^w", "b1_l": "b_1^l", "b1_w": "b_1^w", "rho": r"\rho", "rho_p": r"\rho_p",
               "alpha1": r"\alpha_1", "beta1": r"\beta_1", "alpha2": r"\alpha_2", "beta2": r"\beta_2",
               "k_w": "k_w", "J_m": "J_m", "b_m": "b_m", "K_m": "K_m", "g": "g", "delta0": r"\delta_0",
               "theta1_0": r"\theta_1^0", "theta2_0": r"\theta_2^0"}


def vsa_symbolic() -> dict:
    """Eqs. (23)-(25) in SymPy, the parameters as symbols.

    Returns ``x, u, p`` (symbol tuples), ``F`` (7x1 Matrix, eq. 25), the pieces of the
    derivation for the book (``M, Bf, N, Tau`` of eq. 23, ``Jm, Bm, Vm, Sm`` of eq. 24,
    ``delta1, delta2, T1, T2, tau_E``), the compressions as constraint expressions and
    ``output_index = (0, 1)``. A slack tendon carries no tension: ``Max(delta, 0)``.

    Examples
    --------
    >>> s = vsa_symbolic()
    >>> s["F"].shape, len(s["p"])
    ((7, 1), 22)
    """
    import sympy as sp

    psi1, dpsi1, dzeta1, th1, th2, dth1, dth2 = sp.symbols(
        "psi_1 dpsi_1 dzeta_1 theta_1 theta_2 dtheta_1 dtheta_2", real=True)
    I1, I2, Iw = sp.symbols("I_1 I_2 I_w", real=True)
    p = tuple(sp.Symbol(PARAM_LATEX[n], real=True) for n in VSAParams.field_names())
    P = dict(zip(VSAParams.field_names(), p))

    delta1 = P["delta0"] - P["rho"] * (psi1 + sp.pi / 2) + P["rho_p"] * (th1 - P["theta1_0"])
    delta2 = P["delta0"] + P["rho"] * (psi1 + sp.pi / 2) - P["rho_p"] * (th2 - P["theta2_0"])
    c1, c2 = sp.Max(delta1, 0), sp.Max(delta2, 0)
    T1 = P["alpha1"] * c1**2 + P["beta1"] * c1
    T2 = P["alpha2"] * c2**2 + P["beta2"] * c2
    tau_E = P["rho"] * (T1 - T2)

    # link + wheel, eq. (23): M psi'' + B psi' + N = Tau
    M11 = P["m1_l"] * P["Lc1_l"]**2 + P["m1_w"] * P["Lc1_w"]**2 + P["J1_l"] + P["J1_w"]
    M = sp.Matrix([[M11, P["J1_w"]], [P["J1_w"], P["J1_w"]]])
    Bf = sp.diag(P["b1_l"], P["b1_w"])
    N = sp.Matrix([P["g"] * (P["m1_l"] * P["Lc1_l"] + P["m1_w"] * P["Lc1_w"]) * sp.cos(psi1), 0])
    Tau = sp.Matrix([tau_E, P["k_w"] * Iw])
    psi_dd = M.inv() * (Tau - Bf * sp.Matrix([dpsi1, dzeta1]) - N)

    # motors, eq. (24): Jm theta'' + Bm theta' + Vm = Sm I
    Jm, Bm, Sm = sp.diag(P["J_m"], P["J_m"]), sp.diag(P["b_m"], P["b_m"]), sp.diag(P["K_m"], P["K_m"])
    Vm = sp.Matrix([P["rho_p"] * T1, -P["rho_p"] * T2])
    th_dd = Jm.inv() * (Sm * sp.Matrix([I1, I2]) - Bm * sp.Matrix([dth1, dth2]) - Vm)

    F = sp.Matrix([dpsi1, psi_dd[0], psi_dd[1], dth1, dth2, th_dd[0], th_dd[1]])
    return {"x": (psi1, dpsi1, dzeta1, th1, th2, dth1, dth2), "u": (I1, I2, Iw), "p": p, "F": F,
            "M": M, "Bf": Bf, "N": N, "Tau": Tau, "Jm": Jm, "Bm": Bm, "Vm": Vm, "Sm": Sm,
            "delta1": delta1, "delta2": delta2, "T1": T1, "T2": T2, "tau_E": tau_E,
            "output_index": (0, 1), "constraints": [("delta1", delta1), ("delta2", delta2)]}


class VSAModel(NEEMixin, SymbolicModel):
    """The reaction-wheel VSA robot, eqs. (23)-(25), derived in SymPy.

    State ``x = [psi1, dpsi1, dzeta1, theta1, theta2, dtheta1, dtheta2]`` (rad, rad/s),
    input ``u = [I1, I2, Iw]`` (A), output ``y = [psi1, dpsi1]``; encoders on the link, the
    wheel (``zeta1``, not a state) and the two actuators.

    Parameters
    ----------
    params : VSAParams, optional
        Physical parameters (default: the paper's).
    constraints : Constraints, optional
        The sets X and U (default :data:`~vsa.core.params.PAPER_CONSTRAINTS`).

    Examples
    --------
    >>> m = VSAModel()
    >>> x_eq, u_eq = m.equilibrium()
    >>> bool(np.allclose(m.f(x_eq, u_eq), 0.0, atol=1e-12))
    True
    >>> [a.shape for a in m.jacobians(x_eq, u_eq)]
    [(7, 7), (7, 3)]
    """

    state_names = ("psi1", "dpsi1", "dzeta1", "theta1", "theta2", "dtheta1", "dtheta2")
    input_names = ("I1", "I2", "Iw")
    output_names = ("psi1", "dpsi1")
    state_units = ("rad", "rad/s", "rad/s", "rad", "rad", "rad/s", "rad/s")
    input_units = ("A", "A", "A")
    output_units = ("rad", "rad/s")
    state_labels = (r"$\psi_1$", r"$\dot\psi_1$", r"$\dot\zeta_1$", r"$\theta_1$", r"$\theta_2$",
                    r"$\dot\theta_1$", r"$\dot\theta_2$")
    input_labels = (r"$I_1$", r"$I_2$", r"$I_w$")
    output_labels = (r"$\psi_1$", r"$\dot\psi_1$")
    encoders = (Encoder("psi1", 0, 1), Encoder("zeta1", None, 2), Encoder("theta1", 3, 5),
                Encoder("theta2", 4, 6))

    def __init__(self, params: VSAParams | None = None, constraints: Constraints | None = None) -> None:
        self.params = VSAParams() if params is None else params
        self.constraints = PAPER_CONSTRAINTS if constraints is None else constraints
        super().__init__(self.params.as_vector(), vsa_symbolic, self.constraints.bounds(),
                         self.constraints.u_lower, self.constraints.u_upper)

    def _holding_tensions(self, x: np.ndarray) -> np.ndarray:
        """The currents that hold the motors still in state ``x``: ``K_m I1 = rho_p T1``, ``K_m I2 = -rho_p T2``."""
        p = self.params
        T1, T2 = self.tensions(x)
        return np.array([p.rho_p * T1 / p.K_m, -p.rho_p * T2 / p.K_m, 0.0])

    def equilibrium(self, psi: float = -np.pi / 2) -> tuple[np.ndarray, np.ndarray]:
        """Rest state holding the link at ``psi`` (rad) with the least co-contraction, and its currents.

        The springs balance gravity, ``rho (T1 - T2) = g (m_l Lc_l + m_w Lc_w) cos(psi)``, the
        less loaded spring kept at ``delta0``; ``ValueError`` if the springs cannot hold the link
        there inside the compression bounds.
        """
        from scipy.optimize import brentq

        p = self.params
        def t1(d: float) -> float:
            return float(self.nee_element_tension(1, d))

        def t2(d: float) -> float:
            return float(self.nee_element_tension(2, d))

        tg = p.gravity_moment * math.cos(psi)
        hi = self.constraints.compression[1] if self.constraints.compression else 1.0
        one_pulls = tg >= p.rho * (t1(p.delta0) - t2(p.delta0))      # spring 1 must pull harder

        def fun(d: float) -> float:     # the net torque with the other spring at delta0
            return p.rho * ((t1(d) - t2(p.delta0)) if one_pulls else (t1(p.delta0) - t2(d))) - tg

        if (fun(hi) < 0) if one_pulls else (fun(hi) > 0):
            raise ValueError(f"psi={psi}: the springs cannot hold the link there inside the compression "
                             f"bounds (gravity torque {tg:.3f} N m)")
        d = brentq(fun, 0.0, hi, xtol=1e-15)
        d1, d2 = (d, p.delta0) if one_pulls else (p.delta0, d)
        th1 = p.theta1_0 + (d1 - p.delta0 + p.rho * (psi + np.pi / 2)) / p.rho_p
        th2 = p.theta2_0 - (d2 - p.delta0 - p.rho * (psi + np.pi / 2)) / p.rho_p
        x = np.array([psi, 0.0, 0.0, th1, th2, 0.0, 0.0])
        return x, self._holding_tensions(x)

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The experiment's start: link hanging (psi1 = -pi/2), motors at ``theta_i^0``, at rest; and its currents."""
        p = self.params
        x = np.array([-np.pi / 2, 0.0, 0.0, p.theta1_0, p.theta2_0, 0.0, 0.0])
        return x, self._holding_tensions(x)
