"""The two defects of the authors' public MATLAB tutorial (ARMSLab/slmpc, 2018), emulated on SLMPC.

Book chapter: ``book/09_errata.ipynb``.

The tutorial's SLMPC differs from the paper's equations in two places, each reproduced by one
overridden stage of :class:`TutorialDefectsSLMPC`: the **late affine term** (``calc_hp.m``, in
:meth:`~TutorialDefectsSLMPC.condense`: ``x^{k+i}`` gets ``sum_{m<=i-2} A_d^m K_d``, the correct
prediction minus ``A_d^{i-1} K_d``) and the **stale derivative** (``RK4.m``, in
:meth:`~TutorialDefectsSLMPC.linearize_at`: ``K = f(x^{k-1}, u^{k-1}) - A_c x^k - B_c u^{k-1}``).
:func:`horizon_predictions` compares the predictions with the plant, :func:`run_variants` and
:func:`defect_summary` the closed loops; a run that leaves the physical envelope (the model has no
mechanical stops, :func:`envelope_exit`) is cut there.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from ..core.checks import positive
from ..core.integrators import rk4_step
from ..core.prediction import prediction_matrices
from ..core.qp import DenseQP
from ..core.slmpc import SLMPC, SLMPCSettings
from .metrics import rmse_deg
from .reference import Reference
from .simulate import SimResult, simulate

#: Limits of the physical envelope (:func:`envelope_exit`): the largest link-angle error (deg)
#: before the link counts as lost, and the largest compression as a multiple of its upper bound.
ENVELOPE: dict[str, float] = {"max_link_error_deg": 90.0, "compression_factor": 2.0}

#: The four combinations of the two defects: name -> (late_affine, stale_derivative).
VARIANTS: dict[str, tuple[bool, bool]] = {"correct": (False, False), "late affine": (True, False),
                                          "stale derivative": (False, True), "both defects": (True, True)}


def late_affine_shift(A_d: np.ndarray, K_d: np.ndarray, n_p: int) -> np.ndarray:
    """What the late affine term takes from the predicted states, (n_p + 1, n_x): row ``i``, ``A_d^{i-1} K_d``.

    Row 0 is zero; the defective ``x^{k+i}`` is the correct one minus row ``i``.

    Examples
    --------
    >>> late_affine_shift(2 * np.eye(1), np.ones(1), 3).ravel().tolist()
    [0.0, 1.0, 2.0, 4.0]
    """
    out = np.zeros((n_p + 1, A_d.shape[0]))
    v = np.asarray(K_d, dtype=float)
    for i in range(1, n_p + 1):
        out[i] = v
        v = A_d @ v
    return out


def predict_states(A_d: np.ndarray, B_d: np.ndarray, K_d: np.ndarray, x: np.ndarray, u_seq: np.ndarray,
                   late_affine: bool = False) -> np.ndarray:
    """States ``x^k ... x^{k+N}`` (N+1, n_x) for inputs ``u_seq`` (N, n_u), in the matrix form of eq. (20).

    ``xtilde = P_x x + H_x utilde + E_x K_d``; with ``late_affine`` the rows of ``E_x`` are
    accumulated one step late, as in ``calc_hp.m`` (row ``i``: ``sum_{m=0}^{i-2} A_d^m``).

    Examples
    --------
    The defect removes the affine term from the first step only:

    >>> A, B, K = np.eye(1), np.zeros((1, 1)), np.ones(1)
    >>> predict_states(A, B, K, np.zeros(1), np.zeros((3, 1)), late_affine=True).ravel().tolist()
    [0.0, 0.0, 1.0, 2.0]
    """
    u_seq = np.atleast_2d(np.asarray(u_seq, dtype=float))
    N, n_x = u_seq.shape[0], A_d.shape[0]
    pred = prediction_matrices(A_d, B_d, np.eye(n_x), np.zeros((n_x, u_seq.shape[1])), N)
    E_x = pred.E_x.reshape(N + 1, n_x, n_x)
    if late_affine:
        E_x = np.concatenate([np.zeros((1, n_x, n_x)), E_x[:-1]])
    xs = pred.P_x @ np.asarray(x, float) + pred.H_x @ u_seq.reshape(-1)
    return xs.reshape(N + 1, n_x) + E_x @ np.asarray(K_d, float)


class TutorialDefectsSLMPC(SLMPC):
    """SLMPC with the defects of the authors' MATLAB tutorial switched on or off (both off: SLMPC exactly).

    ``late_affine`` (``calc_hp.m``) overrides :meth:`condense`, ``stale_derivative`` (``RK4.m``)
    :meth:`linearize_at`; ``settings`` and ``**overrides`` are :class:`~vsa.core.slmpc.SLMPC`'s.
    :attr:`previous_state` is the state of the previous :meth:`linearize_at` call (``None`` after
    :meth:`reset`: the first call uses the derivative at the current state, as the tutorial starts
    at rest).
    """

    def __init__(self, model, late_affine: bool = True, stale_derivative: bool = True,
                 settings: SLMPCSettings | None = None, **overrides) -> None:
        self.late_affine, self.stale_derivative = bool(late_affine), bool(stale_derivative)
        super().__init__(model, settings, **overrides)
        defects = [n for n, on in (("late affine", late_affine), ("stale derivative", stale_derivative)) if on]
        self.name = "SLMPC" + (f" ({', '.join(defects)})" if defects else "")

    def reset(self) -> None:
        """Forget the warm start, the plan, the disturbance estimates and the previous state."""
        super().reset()
        self.previous_state: np.ndarray | None = None

    def linearize_at(self, x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, ...]:
        """Stage 1; with ``stale_derivative``: ``K = f(x_prev, u_prev) - A_c x - B_c u_prev``, Jacobians at ``x``.

        ``x_prev`` is :attr:`previous_state`, which this call then replaces by ``x``.
        """
        A_c, B_c, K = super().linearize_at(x, u_prev)
        if self.stale_derivative:
            if self.previous_state is not None:
                K = self.model.f(self.previous_state, u_prev) - A_c @ x - B_c @ u_prev
            self.previous_state = np.array(x, dtype=float)
        return A_c, B_c, K

    def condense(self, A_d: np.ndarray, B_d: np.ndarray, K_d: np.ndarray, x: np.ndarray, u_prev: np.ndarray,
                 r: np.ndarray) -> DenseQP:
        """Stage 3; with ``late_affine`` the QP of the defective prediction ``x^{k+i} - s_i``.

        With ``s_i = A_d^{i-1} K_d`` (:func:`late_affine_shift`) the output error ``C (x^{k+i} - s_i)
        - r^{k+i}`` is the correct one against the reference ``r^{k+i} + C s_i`` (the linear term
        changes), and the bounds of the constrained rows ``V x^{k+i} + c`` move up by ``V s_i``.
        """
        if not self.late_affine:
            return super().condense(A_d, B_d, K_d, x, u_prev, r)
        s = late_affine_shift(A_d, K_d, self.horizon)
        qp = super().condense(A_d, B_d, K_d, x, u_prev, r + s[:-1] @ self.model.C.T)
        rows = qp.blocks["state"]
        dv = (s[1:] @ self.layout.Vs.T).reshape(-1)
        qp.lower[rows] += dv
        qp.upper[rows] += dv
        return qp


def horizon_predictions(model, x: np.ndarray, u_prev: np.ndarray, u_seq: np.ndarray, x_previous: np.ndarray,
                        Ts: float = 0.01, substeps: int = 2, variants: Mapping | None = None) -> dict:
    """States ``x^k ... x^{k+N}`` (N+1, n_x) over one horizon: ``"plant"`` and one per variant.

    Each variant's model is linearized at ``(x, u_prev)`` by the stages of
    :class:`TutorialDefectsSLMPC` (the stale derivative from ``x_previous``, the state at ``k-1``),
    discretized exactly and rolled out with ``u_seq`` (N, n_u) (:func:`predict_states`); the plant
    is the nonlinear model integrated by RK4 (``substeps`` per sample), ``u_seq`` held each sample.

    Examples
    --------
    From rest (so the stale derivative changes nothing), with the input held:

    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> p = horizon_predictions(m, x0, u0, np.tile(u0, (5, 1)), x0)
    >>> err = {k: float(np.abs(v - p["plant"]).max()) for k, v in p.items()}
    >>> err["correct"] < 1e-6, err["stale derivative"] < 1e-6, err["late affine"] > 1e-3
    (True, True, True)
    """
    u_seq = np.atleast_2d(np.asarray(u_seq, dtype=float))
    xs = [np.asarray(x, dtype=float)]
    for u in u_seq:
        xs.append(rk4_step(model.f, xs[-1], u, Ts, substeps))
    out = {"plant": np.array(xs)}
    for name, (late, stale) in (variants or VARIANTS).items():
        c = TutorialDefectsSLMPC(model, late, stale, Ts=Ts, horizon=u_seq.shape[0])
        c.previous_state = np.asarray(x_previous, dtype=float) if stale else None
        A_d, B_d, K_d = c.discretize_model(*c.linearize_at(xs[0], np.asarray(u_prev, float)))
        out[name] = predict_states(A_d, B_d, K_d, xs[0], u_seq, late_affine=late)
    return out


def envelope_exit(result, model, max_link_error_deg: float = ENVELOPE["max_link_error_deg"],
                  compression_factor: float = ENVELOPE["compression_factor"]) -> dict | None:
    """The first sample at which a run leaves the robot's physical envelope, or ``None``.

    The model has no stops (the link may turn any number of revolutions, the spring law is
    extrapolated to any compression). A run describes no real robot from the first sample at which
    the link is lost, ``|psi1 - psi1_ref| > max_link_error_deg``, or a spring is compressed beyond
    ``compression_factor`` times its upper bound. Returns ``k``, ``t`` (s), ``reason``,
    ``link_error_deg`` and ``compression_mm`` at the exit.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, _ = m.initial_state()
    >>> X = np.tile(x0, (3, 1)); X[2, 0] += np.pi          # half a revolution at k = 2
    >>> run = SimpleNamespace(t=np.arange(3) * 0.01, x=X, y=X[:, :2], r=np.tile(X[0, :2], (3, 1)))
    >>> out = envelope_exit(run, m)
    >>> out["k"], out["reason"]
    (2, 'link lost: |psi1 - psi1_ref| = 180 deg > 90 deg')
    """
    lim = positive(max_link_error_deg, "max_link_error_deg", "deg")
    factor = positive(compression_factor, "compression_factor")
    err = np.rad2deg(np.abs(np.asarray(result.y, float)[:, 0] - np.asarray(result.r, float)[:, 0]))
    comp = np.atleast_2d(model.compressions(np.asarray(result.x, float)))
    upper = float(model.constraints.compression[1])
    lost, beyond = ~(err <= lim), ~np.all(comp <= factor * upper, axis=1)     # NaN counts as lost
    bad = np.flatnonzero(lost | beyond)
    if bad.size == 0:
        return None
    k = int(bad[0])
    reasons = [f"link lost: |psi1 - psi1_ref| = {err[k]:.0f} deg > {lim:g} deg"] if lost[k] else []
    if beyond[k]:
        j = int(np.argmax(comp[k]))
        reasons.append(f"spring {j + 1} beyond its travel: delta{j + 1} = {1e3 * comp[k, j]:.0f} mm "
                       f"> {factor:g} x {1e3 * upper:g} mm")
    return {"k": k, "t": float(np.asarray(result.t)[k]), "reason": "; ".join(reasons),
            "link_error_deg": float(err[k]), "compression_mm": (1e3 * comp[k]).tolist()}


def _cut(result: SimResult, exit_: dict) -> SimResult:
    """The run's samples ``0 ... exit_["k"]``, the exit recorded in ``meta["envelope_exit"]``."""
    n, N = exit_["k"] + 1, result.t.shape[0]
    cut = {f.name: getattr(result, f.name) for f in dataclasses.fields(result)}
    cut = {k: v[:n] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == N else v for k, v in cut.items()}
    return SimResult(**cut | {"meta": {**result.meta, "envelope_exit": exit_},
                              "stage_times": {k: a[:n] for k, a in result.stage_times.items()}})


def run_variants(model, reference: Reference, variants: Mapping | None = None, plant=None, substeps: int = 2,
                 stop_outside_envelope: bool = True, **overrides) -> dict[str, SimResult]:
    """Closed-loop runs of :class:`TutorialDefectsSLMPC`, one per variant (default :data:`VARIANTS`).

    Every controller samples at ``reference.Ts`` with the SLMPC ``**overrides``; ``plant`` (default
    ``model``) is simulated. A run that leaves the physical envelope (:func:`envelope_exit`) is cut
    at its first sample outside, the exit in ``meta["envelope_exit"]``, unless
    ``stop_outside_envelope`` is false.
    """
    plant = model if plant is None else plant
    out = {}
    for name, (late, stale) in (variants or VARIANTS).items():
        res = simulate(TutorialDefectsSLMPC(model, late, stale, Ts=reference.Ts, **overrides), plant, reference,
                       substeps=substeps)
        exit_ = envelope_exit(res, plant) if stop_outside_envelope else None
        out[name] = res if exit_ is None else _cut(res, exit_)
    return out


def defect_summary(results: Mapping[str, SimResult], model, **limits: float) -> dict[str, dict]:
    """Per run: ``envelope_exit`` (:func:`envelope_exit` with ``limits``), ``rmse_deg`` (``nan`` for a
    run that left the envelope: its error describes no robot), ``max_violation`` (the largest state
    constraint violation relative to its range) and ``worst`` (its constraint), ``status`` counts."""
    rows = model.state_constraints
    out = {}
    for name, res in results.items():
        rel = rows.violation(res.x) / (rows.upper - rows.lower)
        st, counts = np.unique(np.asarray(res.status), return_counts=True)
        exit_ = envelope_exit(res, model, **limits)
        out[name] = {"envelope_exit": exit_, "rmse_deg": rmse_deg(res) if exit_ is None else float("nan"),
                     "max_violation": float(rel.max()), "worst": rows.names[int(np.argmax(rel.max(axis=0)))],
                     "status": {s: int(c) for s, c in zip(st.tolist(), counts.tolist())}}
    return out
