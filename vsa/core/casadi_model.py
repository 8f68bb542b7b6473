"""The SymPy model in CasADi: its right-hand side and its discrete dynamics, for the NMPCs' derivatives.

Book chapter: ``book/07_nmpc.ipynb``.

:func:`sympy_to_casadi` walks the SymPy expression tree of the *same* model everything else
uses (there is no second copy of the dynamics); :func:`to_casadi` applies it to ``model.F_sym``;
:func:`discrete_dynamics` integrates it over one sample with the plant's
:func:`~vsa.core.integrators.rk4_step`, plus an additive disturbance ``w`` (offset-free tracking).
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from typing import Any

import casadi as ca
import numpy as np
import sympy as sp

from .integrators import rk4_step

_FUNCTIONS = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.asin: ca.asin, sp.acos: ca.acos,
              sp.atan: ca.atan, sp.atan2: ca.atan2, sp.sinh: ca.sinh, sp.cosh: ca.cosh, sp.tanh: ca.tanh,
              sp.exp: ca.exp, sp.log: ca.log, sp.Abs: ca.fabs, sp.sign: ca.sign,
              sp.Max: lambda *a: functools.reduce(ca.fmax, a), sp.Min: lambda *a: functools.reduce(ca.fmin, a),
              sp.StrictGreaterThan: lambda a, b: a > b, sp.GreaterThan: lambda a, b: a >= b,
              sp.StrictLessThan: lambda a, b: a < b, sp.LessThan: lambda a, b: a <= b,
              sp.And: lambda *a: functools.reduce(ca.logic_and, a),
              sp.Or: lambda *a: functools.reduce(ca.logic_or, a), sp.Not: ca.logic_not}


def _to_ca(e: sp.Basic, memo: dict) -> Any:
    """One SymPy expression in CasADi; ``memo`` holds the translated sub-trees and the symbols."""
    if e in memo:
        return memo[e]
    if e.is_Symbol:
        raise ValueError(f"symbol {e} has no CasADi value (pass it in `mapping`)")
    if e.is_number:
        out = float(e)
    elif isinstance(e, sp.Piecewise):
        out = _to_ca(e.args[-1][0], memo)
        if e.args[-1][1] is not sp.true:      # no branch taken: NaN, as SymPy's nan
            out = ca.if_else(_to_ca(e.args[-1][1], memo), out, np.nan)
        for expr, cond in reversed(e.args[:-1]):
            out = ca.if_else(_to_ca(cond, memo), _to_ca(expr, memo), out)
    elif isinstance(e, sp.Heaviside):         # 0 at the kink, as the numeric model
        out = ca.if_else(_to_ca(e.args[0], memo) > 0, 1.0, 0.0)
    else:
        args = [_to_ca(a, memo) for a in e.args]
        if e.is_Add:
            out = functools.reduce(lambda a, b: a + b, args)
        elif e.is_Mul:
            out = functools.reduce(lambda a, b: a * b, args)
        elif e.is_Pow:
            ex = e.args[1]
            out = (ca.sqrt(args[0]) if ex == sp.Rational(1, 2) else 1.0 / args[0] if ex == -1
                   else ca.constpow(args[0], float(ex)) if ex.is_number else ca.power(*args))
        elif type(e) in _FUNCTIONS:
            out = _FUNCTIONS[type(e)](*args)
        else:
            raise NotImplementedError(f"cannot translate {type(e).__name__} ({e}) to CasADi")
    memo[e] = out
    return out


def sympy_to_casadi(exprs: Iterable[sp.Basic], mapping: Mapping[sp.Symbol, Any]) -> list:
    """SymPy expressions in CasADi, ``mapping`` giving every free symbol its CasADi value.

    Common subexpressions are eliminated first (a shared sub-tree becomes one node). Translated:
    numbers, ``Add Mul Pow``, the elementary functions, ``Max Min`` (``fmax fmin``), ``Heaviside``,
    ``Piecewise`` and relations (``if_else``); anything else raises ``NotImplementedError``.

    Examples
    --------
    >>> x = sp.Symbol("x"); xs = ca.SX.sym("x")
    >>> g = ca.Function("g", [xs], sympy_to_casadi([sp.Max(x, 0) ** 2 + sp.cos(sp.pi * x)], {x: xs}))
    >>> float(g(-1.0)), float(g(2.0))
    (-1.0, 5.0)
    """
    repl, exprs = sp.cse([sp.sympify(e) for e in exprs], optimizations=None)
    memo: dict = dict(mapping)
    for sym, sub in repl:
        memo[sym] = _to_ca(sub, memo)
    return [_to_ca(e, memo) for e in exprs]


@functools.lru_cache(maxsize=16)
def _parametric(F: sp.ImmutableMatrix, x: tuple, u: tuple, p: tuple) -> ca.Function:
    """``F(x, u, p)`` as an SX Function, translated once per model class."""
    xs, us, ps = ca.SX.sym("x", len(x)), ca.SX.sym("u", len(u)), ca.SX.sym("p", len(p))
    mapping = {**dict(zip(x, ca.vertsplit(xs))), **dict(zip(u, ca.vertsplit(us))), **dict(zip(p, ca.vertsplit(ps)))}
    return ca.Function("F", [xs, us, ps], [ca.vertcat(*sympy_to_casadi(list(F), mapping))],
                       ["x", "u", "p"], ["xdot"])


def to_casadi(model) -> ca.Function:
    """The model's ``F(x, u)`` (eq. 1 / 25) as a CasADi SX Function, its parameters substituted.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> bool(np.allclose(np.array(to_casadi(m)(x0, u0)).ravel(), m.f(x0, u0), rtol=1e-12, atol=1e-12))
    True
    """
    Fp = _parametric(sp.ImmutableMatrix(model.F_sym), tuple(model.x_sym), tuple(model.u_sym), model.p_sym)
    subs = model.params_subs()
    xs, us = ca.SX.sym("x", model.n_x), ca.SX.sym("u", model.n_u)
    return ca.Function("F", [xs, us], [Fp(xs, us, ca.DM([subs[s] for s in model.p_sym]))], ["x", "u"], ["xdot"])


def discrete_dynamics(F: ca.Function, Ts: float, substeps: int = 2) -> ca.Function:
    """``Phi(x, u, w) -> x_next``: ``substeps`` RK4 steps (the plant's) of ``F + w`` over ``Ts``, ``u`` held.

    ``w`` (n_x,), in the units of ``xdot``, is an additive disturbance held over the sample; pass
    ``0`` for none (the numbers are then those of ``F`` alone).

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> Phi = discrete_dynamics(to_casadi(m), 0.01, 2)
    >>> bool(np.allclose(np.array(Phi(x0, u0, 0)).ravel(), rk4_step(m.f, x0, u0, 0.01, 2)))
    True
    """
    n_x, n_u = F.size1_in(0), F.size1_in(1)
    x, u, w = ca.SX.sym("x", n_x), ca.SX.sym("u", n_u), ca.SX.sym("w", n_x)
    xk = rk4_step(lambda xi, ui: F(xi, ui) + w, x, u, Ts, substeps)
    return ca.Function("Phi", [x, u, w], [xk], ["x", "u", "w"], ["x_next"])
