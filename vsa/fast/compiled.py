"""Generated and compiled C for the controllers' model stages: CompiledSLMPC, CompiledRTI.

Book chapter: ``book/10_sampling_time.ipynb``.

:class:`CompiledSLMPC` runs linearize + discretize + condense of one SLMPC step (eqs. 2-22) as
*one* CasADi function ``(x, u_prev, r) -> (H, f, A_state', lower, upper, theta)`` generated from
the same SymPy model, compiled with the system C compiler, cached on disk (:mod:`vsa.fast.cache`)
and called through ``Function.buffer()`` on preallocated arrays (no conversions per call).
:class:`CompiledRTI` compiles the RTI's stage linearization the same way.

* **Discretization.** ``expm([[A_c, B_c, K], [0, 0, 0]] Ts)`` by scaling and squaring of a Taylor
  polynomial (Horner), after a diagonal similarity of the states in powers of two (exact in floating
  point; LAPACK's balancing at the initial state): unbalanced, ``||A_c Ts||_1 = 8.9`` for the VSA
  at 10 ms, balanced 0.46. Order and squarings (:func:`taylor_parameters`) make the a-priori bound
  :func:`taylor_error_bound` at most ``1e-13`` for every balanced ``theta = ||A_c Ts||_1 <=
  theta_max``; ``theta`` is an output, and a step beyond ``theta_max`` runs the numpy stages.
* **Condensing in O(n_p) code.** The horizon loops are CasADi ``mapaccum`` loops of small SX step
  functions, every block-Toeplitz matrix one gather with a constant index table (data, not code).
  Block ``(j, k)``, ``j <= k``, of the Hessian ``Y' Q Y`` is ``sum_{t <= n_p-1-k} Y_{t+k-j}' Q Y_t``
  (``Y_l = C S_l + D`` the output step responses): one prefix sum per diagonal ``k - j``. (The
  unrolled products are O(n_p^3) lines of C: gcc needed 26 s at n_p = 20.)
* **Memory.** CasADi is column-major: the function writes the *transposed* state rows, whose
  memory is the row-major ``A`` that DAQP reads.
"""
from __future__ import annotations

import atexit
import ctypes
import hashlib
import math
import os
import platform
import shlex
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.linalg

from ..core.casadi_model import to_casadi
from ..core.controller import settings_with
from ..core.qp import DenseQP
from ..core.rti import RTI
from ..core.slmpc import SLMPC, SLMPCSettings
from .cache import Cache, CacheError, env_flag

#: Flags of the C compiler (part of the cache key).
COMPILER_FLAGS = ("-O2", "-shared", "-fPIC")

#: Relative accuracy the Taylor scaling and squaring is designed for.
EXPM_TOL = 1e-13

#: Smallest ``theta_max`` (balanced ``||A_c Ts||_1``) the compiled discretization covers.
THETA_MAX_MIN = 2.0

_LOOP_BASE = 21     # iterations of one flat mapaccum level (CasADi builds longer flat loops slowly)


class CompileError(RuntimeError):
    """No C compiler works, the compilation failed or its cache cannot be used (the message says why)."""


# --------------------------------------------------------------------------------------
# Exact discretization by Taylor scaling and squaring
# --------------------------------------------------------------------------------------
def taylor_error_bound(theta: float, order: int, squarings: int) -> float:
    """A-priori relative error of the Taylor scaling and squaring of ``e^X``, ``||X||_1 = theta``.

    With ``eta = theta / 2^s``: ``T_m(Y) = e^Y (I + Delta)``, ``||Delta|| <= e^eta eta^m / (m+1)! / (1 -
    eta/(m+2))`` (``eta^m``, not ``eta^(m+1)``: the integral block of the augmented matrix lags one
    power), and ``s`` squarings give ``(1 + delta)^(2^s) - 1``; ``inf`` when ``eta >= m + 2``.

    Examples
    --------
    >>> taylor_error_bound(2.0, 8, 5) < 2.5e-14
    True
    """
    eta = theta / 2.0 ** squarings
    if eta >= order + 2:
        return math.inf
    log_delta = eta + order * math.log(eta) - math.lgamma(order + 2) if eta > 0 else -math.inf
    return math.expm1(2.0 ** squarings * math.log1p(math.exp(log_delta) / (1.0 - eta / (order + 2))))


def taylor_parameters(theta_max: float, tol: float = EXPM_TOL) -> tuple[int, int]:
    """``(order, squarings)``: the fewest products (then squarings) bounded by ``tol / 4`` to ``theta_max``.

    Examples
    --------
    >>> taylor_parameters(2.0)
    (8, 5)
    """
    best = None
    for s in range(40):
        m = next((m for m in range(2, 31) if taylor_error_bound(theta_max, m, s) <= tol / 4), None)
        if m is not None and (best is None or (m - 1 + s, s) < best[0]):
            best = ((m - 1 + s, s), (m, s))
    return best[1]


def zoh_taylor(A, G, h: float, order: int, squarings: int, scale=None) -> tuple:
    """``e^{A h}``, ``int_0^h e^{A s} ds G`` and ``theta = ||S^-1 A S h||_1``, by scaling and squaring.

    The top blocks of ``expm([[A, G], [0, 0]] h)``: Horner's scheme on ``Y = [[A, G], [0, 0]] h / 2^s``,
    then ``[[E, F], [0, I]]^2 = [[E^2, E F + F], [0, I]]``; ``scale``, the diagonal of ``S``, balances
    ``A`` first (exactly, for powers of two).

    Examples
    --------
    >>> A_d, G_d, th = zoh_taylor(ca.DM([[0, 1], [0, 0]]), ca.DM([[0], [1]]), 0.1, 10, 1)
    >>> np.round(np.array(G_d).ravel(), 6).tolist()
    [0.005, 0.1]
    """
    if scale is not None:
        A, G = ca.diag(1.0 / scale) @ A @ ca.diag(scale), ca.diag(1.0 / scale) @ G
    theta = ca.mmax(ca.sum1(ca.fabs(A))) * h
    c, eye = h / 2.0 ** squarings, ca.DM.eye(A.shape[0])
    Ya, Yg = A * c, G * c
    Pa, Pg = eye + Ya * (1.0 / order), Yg * (1.0 / order)
    for k in range(order - 1, 0, -1):
        Pa, Pg = eye + ca.mtimes(Ya, Pa) * (1.0 / k), (ca.mtimes(Ya, Pg) + Yg) * (1.0 / k)
    for _ in range(squarings):
        Pa, Pg = ca.mtimes(Pa, Pa), ca.mtimes(Pa, Pg) + Pg
    if scale is not None:
        Pa, Pg = ca.diag(scale) @ Pa @ ca.diag(1.0 / scale), ca.diag(scale) @ Pg
    return Pa, Pg, theta


# --------------------------------------------------------------------------------------
# Compilation, through the disk cache
# --------------------------------------------------------------------------------------
def compiler() -> list[str]:
    """The C compiler's command line: ``$CC`` shell-split (``"gcc -std=c99"``), else ``cc`` or ``gcc``."""
    cc = os.environ.get("CC", "").strip()
    cmd = shlex.split(cc) if cc else None
    for name in ([cmd[0]] if cmd else ["cc", "gcc"]):
        found = shutil.which(name)
        if found:
            return [found, *(cmd[1:] if cmd else [])]
    raise CompileError(f"C compiler CC={cc!r} not found" if cc else "no C compiler: no cc or gcc on PATH")


def _elf_problem(data: bytes) -> str:
    """Why ``data`` is not a whole ELF shared library, "" if it is (loading a truncated one is a SIGBUS)."""
    if data[:4] != b"\x7fELF" or len(data) < 64 or data[4] not in (1, 2):
        return "not an ELF shared library"
    e, wide = "<" if data[5] == 1 else ">", data[4] == 2          # byte order; 64 or 32 bits
    phoff, shoff = struct.unpack_from(e + ("QQ" if wide else "II"), data, 32 if wide else 28)
    phsize, phnum, shsize, shnum = struct.unpack_from(e + "HHHH", data, 54 if wide else 42)
    seg = e + ("8xQ16xQ" if wide else "4xI8xI")                     # p_offset, p_filesz
    if phsize < struct.calcsize(seg):
        return "not an ELF shared library"
    if phoff + phsize * phnum > len(data) or shoff + shsize * shnum > len(data):
        return "truncated (its headers lie past the end of the file)"
    if any(sum(struct.unpack_from(seg, data, phoff + i * phsize)) > len(data) for i in range(phnum)):
        return "truncated (a segment lies past the end of the file)"
    return ""


def _build(cmd: list[str], source: str, folder: Path, name: str) -> bytes:
    """Compile ``source`` in ``folder``: the library's bytes, checked."""
    src, out = folder / f"{name}.c", folder / f"{name}.so"
    src.write_text(source)
    try:
        proc = subprocess.run([*cmd, *COMPILER_FLAGS, "-o", str(out), str(src), "-lm"], capture_output=True,
                              text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompileError(f"C compiler {shlex.join(cmd)} did not run: {exc}") from None
    if proc.returncode != 0 or not out.is_file():
        first = next((ln for ln in proc.stderr.splitlines() if ln.strip()), f"exit status {proc.returncode}")
        raise CompileError(f"C compiler {shlex.join(cmd)} failed: {first.strip()}")
    data = out.read_bytes()
    problem = _elf_problem(data) if sys.platform.startswith("linux") else ""
    if problem:
        raise CompileError(f"C compiler {shlex.join(cmd)} wrote a library that is {problem}")
    return data


def _executable_folder(folder: Path, variable: str) -> None:
    if os.statvfs(folder).f_flag & os.ST_NOEXEC:
        raise CompileError(f"folder {folder} is on a file system mounted noexec: no library there can be "
                           f"loaded (point {variable} elsewhere)")


def compile_library(fun: ca.Function) -> Path:
    """The shared library of ``fun``'s generated C, from the cache ``Cache("compiled")`` or compiled into it.

    The key is the SHA-256 of the source, the compiler command, :data:`COMPILER_FLAGS`, the CasADi
    version and the machine; a damaged cached library is rebuilt, and the library is loaded once
    (and its symbol found) before it is returned. ``VSA_NO_CACHE=1`` compiles into a temporary folder
    removed at exit. Raises :class:`CompileError` with the reason.
    """
    cmd, name = compiler(), fun.name()
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    gen.add(fun)
    source = gen.dump()
    key = hashlib.sha256("\0".join([source, shlex.join(cmd), *COMPILER_FLAGS, ca.__version__,
                                    platform.machine()]).encode()).hexdigest()[:32]
    if env_flag("VSA_NO_CACHE"):
        folder = Path(tempfile.mkdtemp(prefix="vsa-compiled-"))
        atexit.register(shutil.rmtree, folder, True)
        _executable_folder(folder, "TMPDIR")
        _build(cmd, source, folder, name)
        lib = folder / f"{name}.so"
    else:
        try:
            cache = Cache("compiled")
        except CacheError as exc:
            raise CompileError(str(exc)) from None
        _executable_folder(cache.dir, "VSA_CACHE_DIR")
        try:
            lib = cache.get(key, ".so")
            if lib is None:
                build = cache.build_dir()
                try:
                    data = _build(cmd, source, build, name)
                finally:
                    shutil.rmtree(build, ignore_errors=True)
                lib = cache.put(key, data, ".so")
        except OSError as exc:
            raise CompileError(f"cache folder {cache.dir}: {exc.strerror or exc}") from None
    try:
        getattr(ctypes.CDLL(str(lib)), name)
    except (OSError, AttributeError) as exc:
        lib.unlink(missing_ok=True)                   # (its cache record then fails: rebuilt next time)
        raise CompileError(f"the compiled library cannot be loaded: {exc}") from None
    return lib


def compiled_function(fun: ca.Function) -> ca.Function:
    """``fun`` compiled (:func:`compile_library`) and loaded with ``casadi.external``."""
    return ca.external(fun.name(), str(compile_library(fun)))


# --------------------------------------------------------------------------------------
# The controllers
# --------------------------------------------------------------------------------------
class CompiledSLMPC(SLMPC):
    """:class:`~vsa.core.slmpc.SLMPC` whose model stages are one compiled C function (the dense QP only).

    :meth:`build_qp` gives the numpy SLMPC's QP to rounding (``tests/test_compiled.py``) and returns
    the *same* :class:`~vsa.core.qp.DenseQP` every call, its arrays the bound buffers (overwritten by
    the next call). With :attr:`disturbance` or :attr:`output_disturbance` set, or ``theta`` above
    :attr:`theta_max` (counted in :attr:`n_fallback`), the step runs the numpy stages.

    Attributes
    ----------
    theta_max : float
        Largest balanced ``||A_c Ts||_1`` of the compiled discretization: ``max(2, 4 theta_0)``,
        ``theta_0`` its value at the model's initial state.
    order, squarings : int
        The Taylor parameters (:func:`taylor_parameters`).
    scale : ndarray, shape (n_x,)
        The state balancing (powers of two).
    theta : float
        ``theta`` of the last compiled step.
    n_fallback : int
        Steps beyond ``theta_max`` since construction.
    """

    backend = "compiled"

    def __init__(self, model, settings: SLMPCSettings | None = None, **overrides) -> None:
        settings = settings_with(settings, SLMPCSettings, overrides)
        if settings.blocks is not None:
            raise ValueError("blocks: CompiledSLMPC compiles the dense QP only; use SLMPC(blocks=...)")
        super().__init__(model, settings)
        x0, u0 = model.initial_state()
        A0 = model.linearization(x0, u0)[1] * self.Ts
        finite = bool(np.all(np.isfinite(A0)))
        self.scale = (scipy.linalg.matrix_balance(A0, permute=False, separate=True)[1][0] if finite
                      else np.ones(model.n_x))
        theta0 = float(np.abs(A0 * self.scale[None, :] / self.scale[:, None]).sum(axis=0).max()) if finite else 0.0
        self.theta_max = max(THETA_MAX_MIN, 4.0 * theta0)
        self.order, self.squarings = taylor_parameters(self.theta_max)
        self.theta, self.n_fallback = float("nan"), 0
        self._bind_condenser(compiled_function(self.condenser()))

    def condenser(self) -> ca.Function:
        """``(x, u, r) -> (H, f, At, lower, upper, theta)``: the QP of :meth:`build_qp` as a CasADi function.

        ``r`` is the window (horizon, n_y) in row-major order, ``At`` the transposed state rows.
        """
        lay, m = self.layout, self.model
        n_x, n_u, n_y, n_p, n_c = lay.n_x, lay.n_u, lay.n_y, lay.n_p, lay.n_c
        C, D, Vs, cs = ca.DM(m.C), ca.DM(m.D), ca.DM(lay.Vs), ca.DM(lay.cs)
        n, qy, rw = n_p * n_u, lay.q[:n_y], lay.r[:n_u]
        absolute = lay.input_weight == "absolute"
        # stages 1 + 2 (SX): linearize, discretize, the first carry of the horizon loop
        xs, us = ca.SX.sym("x", n_x), ca.SX.sym("u", n_u)
        xdot = to_casadi(m)(xs, us)
        A_c, B_c = ca.jacobian(xdot, xs), ca.jacobian(xdot, us)
        A_d, G_d, theta = zoh_taylor(A_c, ca.horzcat(B_c, xdot - A_c @ xs - B_c @ us), self.Ts, self.order,
                                     self.squarings, self.scale)
        B_d = G_d[:, :n_u]
        # carry [A_d | A^l B | A^l x | A^l g | S_l | sum_{m<l} A^m g], g = B_d u + K_d, S_l = sum_{m<l} A^m B
        carry0 = ca.densify(ca.horzcat(A_d, B_d, xs, B_d @ us + G_d[:, n_u], ca.SX.zeros(n_x, n_u + 1)))
        lin = ca.Function("vsa_linearize_discretize", [xs, us], [carry0, theta])
        # stage 3a, l = 0 ... n_p: outputs [vec(Y_l); vec(Vs S_l); C x_free_l; Vs x_free_l + cs]
        cr = ca.SX.sym("carry", n_x, n_x + 2 * n_u + 3)
        Ad, Z, Cum = cr[:, :n_x], cr[:, n_x:n_x + n_u + 2], cr[:, n_x + n_u + 2:]
        S, xfree = Cum[:, :n_u], Z[:, n_u] + Cum[:, n_u]
        new = ca.densify(ca.horzcat(Ad, Ad @ Z, Cum + ca.horzcat(Z[:, :n_u], Z[:, n_u + 1])))
        col = ca.vertcat(ca.vec(C @ S + D), ca.vec(Vs @ S), C @ xfree, Vs @ xfree + cs)
        L = n_y * n_u + n_c * n_u + n_y + n_c
        horizon = ca.Function("vsa_horizon_step", [cr], [new, ca.densify(col)]).mapaccum(
            "vsa_horizon", n_p + 1, {"base": min(n_p + 1, _LOOP_BASE)})
        off_vs, off_cx, off_vx = n_y * n_u, n_y * n_u + n_c * n_u, n_y * n_u + n_c * n_u + n_y
        # stage 3b, t = 0 ... n_p-1: Gamma_d(t) = sum_{tau<=t} Y_{tau+d}' Q Y_tau (transposed) and
        # W_j = sum_t Y_t' Q e0_{t+j}; the inputs (Q Y_t)', [Y_t ... Y_{t+n_p-1}], [e0_t ... e0_{t+n_p-1}]
        gam, wacc, yq = ca.SX.sym("gammaT", n_u, n), ca.SX.sym("W", n_u, n_p), ca.SX.sym("QY_t_T", n_u, n_y)
        win, ewin = ca.SX.sym("Y_window", n_y, n), ca.SX.sym("e0_window", n_y, n_p)
        gam_new = yq @ win + gam
        if absolute:                     # Δ'RΔ: block (j, k) is (n_p - max(j, k)) R: one R per t
            gam_new = gam_new + ca.DM(np.tile(np.diag(rw), (1, n_p)))
        hess = ca.Function("vsa_hessian_step", [gam, wacc, yq, win, ewin],
                           [ca.densify(gam_new), ca.densify(yq @ ewin + wacc)]).mapaccum(
            "vsa_hessian", n_p, [0, 1], [0, 1], {"base": min(n_p, _LOOP_BASE)})
        gam0 = np.zeros((n_u, n))
        if not absolute:                 # R on the increments: once, on the diagonal blocks
            gam0[:, :n_u] = np.diag(rw)
        # index tables of the gathers (column-major); Lz is an appended zero
        Lz, a_y, b_u, tt = L * (n_p + 1), np.arange(n_y), np.arange(n_u), np.arange(n_p)
        t_, a_, b_ = np.meshgrid(tt, a_y, b_u, indexing="ij")
        idx_yq, q_yq = (t_ * L + a_ + n_y * b_).ravel(), np.broadcast_to(qy[None, :, None], t_.shape).ravel()
        t_, d_, b_, a_ = np.meshgrid(tt, tt, b_u, a_y, indexing="ij")
        idx_win = np.where(t_ + d_ < n_p, (t_ + d_) * L + a_ + n_y * b_, Lz).ravel()
        t_, j_, a_ = np.meshgrid(tt, tt, a_y, indexing="ij")
        idx_ewin = np.where(t_ + j_ < n_p, (t_ + j_) * n_y + a_, n_p * n_y).ravel()
        idx_cx = (tt[:, None] * L + off_cx + a_y[None, :]).ravel()
        idx_vx = ((tt[:, None] + 1) * L + off_vx + np.arange(n_c)[None, :]).ravel()
        i_, a_, j_, b_ = np.meshgrid(tt, np.arange(n_c), tt, b_u, indexing="ij")   # At[j n_u + b, i n_c + a]
        idx_at = np.where(j_ <= i_, (i_ + 1 - j_) * L + off_vs + a_ + n_c * b_, Lz).ravel()
        Gs = n_u * n_u * n_p             # H block (j, k) = Gamma_|k-j|(n_p-1-max(j,k)), transposed when j > k
        j_, b_, k_, c_ = np.meshgrid(tt, b_u, tt, b_u, indexing="ij")
        up = j_ <= k_
        idx_h = (n_p - 1 - np.maximum(j_, k_)) * Gs + (np.abs(k_ - j_) * n_u + np.where(up, b_, c_)) * n_u \
            + np.where(up, c_, b_)
        idx_h = idx_h.transpose(2, 3, 0, 1).ravel()
        # the MX graph
        x, u, r = ca.MX.sym("x", n_x), ca.MX.sym("u", n_u), ca.MX.sym("r", n_p * n_y)
        c0, th = lin(x, u)
        Yz = ca.vertcat(ca.vec(horizon(c0)[1]), ca.MX(ca.DM(0.0)))
        e0 = ca.vertcat(Yz[idx_cx.tolist()] + ca.repmat(D @ u, n_p, 1) - r, ca.MX(ca.DM(0.0)))
        YQ = ca.reshape(Yz[idx_yq.tolist()] * ca.DM(q_yq), n_u, n_y * n_p)
        windows = ca.reshape(Yz[idx_win.tolist()], n_y, n_p * n)
        ewindows = ca.reshape(e0[idx_ewin.tolist()], n_y, n_p * n_p)
        Gam, Wst = hess(ca.DM(gam0), ca.DM.zeros(n_u, n_p), YQ, windows, ewindows)
        f = ca.vec(Wst[:, (n_p - 1) * n_p:])
        if absolute:                     # + Δ'R ubar: block j gets (n_p - j) R u_prev
            f = f + ca.DM(np.repeat(np.arange(n_p, 0, -1.0), n_u) * np.tile(rw, n_p)) * ca.repmat(u, n_p, 1)
        H = ca.reshape(ca.vec(Gam)[idx_h.tolist()], n, n)
        At = ca.reshape(Yz[idx_at.tolist()], n, n_p * n_c)
        vfree, scale = Yz[idx_vx.tolist()], ca.DM(lay._u_scale)
        lower = ca.vertcat(ca.repmat((ca.DM(lay.u_lower) - u) * scale, n_p, 1), ca.DM(lay._xs_lo) - vfree)
        upper = ca.vertcat(ca.repmat((ca.DM(lay.u_upper) - u) * scale, n_p, 1), ca.DM(lay._xs_hi) - vfree)
        return ca.Function("vsa_condense", [x, u, r], [ca.densify(v) for v in (H, f, At, lower, upper, th)],
                           ["x", "u", "r"], ["H", "f", "At", "lower", "upper", "theta"])

    def _bind_condenser(self, fun: ca.Function) -> None:
        """Preallocated arrays bound to ``fun`` once; they are the memory of the returned QP."""
        lay = self.layout
        n, m_in = lay.T.shape[1], lay.A_in.shape[0]
        m = m_in + lay.n_p * lay.n_c
        self._x, self._u, self._r = np.zeros(lay.n_x), np.zeros(lay.n_u), np.zeros((lay.n_p, lay.n_y))
        self._theta = np.zeros(1)
        self._qp = DenseQP(H=np.zeros((n, n)), f=np.zeros(n), A=np.zeros((m, n)), lower=np.zeros(m),
                           upper=np.zeros(m), blocks=lay.blocks)
        self._qp.A[:m_in] = lay.A_in
        self._buf, self._eval = fun.buffer()
        for i, a in enumerate((self._x, self._u, self._r)):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self._qp.H, self._qp.f, self._qp.A[m_in:], self._qp.lower, self._qp.upper,
                               self._theta)):
            self._buf.set_res(i, memoryview(a))

    def build_qp(self, x: np.ndarray, u_prev: np.ndarray, r: np.ndarray) -> tuple[DenseQP, dict]:
        """Stages 1-3 in the compiled function: the QP (one object for all calls), ``{"build": seconds}``."""
        if self.disturbance is not None or self.output_disturbance is not None:
            return super().build_qp(x, u_prev, r)
        t0 = time.perf_counter()
        self._x[:], self._u[:], self._r[:] = x, u_prev, r
        self._eval()
        self.theta = float(self._theta[0])
        if not self.theta <= self.theta_max or self._buf.ret() != 0:    # outside the Taylor bound (or NaN)
            self.n_fallback += 1
            return super().build_qp(x, u_prev, r)
        return self._qp, {"build": time.perf_counter() - t0}


class CompiledRTI(RTI):
    """:class:`~vsa.core.rti.RTI` whose stage linearization (:meth:`linearizer`) is compiled C."""

    backend = "compiled"

    def linearizer(self) -> ca.Function:
        """The RTI's :meth:`~vsa.core.rti.RTI.linearizer`, compiled and loaded (``casadi.external``)."""
        return compiled_function(super().linearizer())
