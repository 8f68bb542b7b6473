"""Closed-loop simulation: the nonlinear plant between samples, the input held (zero-order hold).

Book chapter: ``book/06_closed_loop.ipynb``.

The plant is the nonlinear model integrated by :func:`~vsa.core.integrators.rk4_step`,
``substeps`` steps per sample (the tests check it against ``scipy.integrate.solve_ivp``). Each
controller call is timed with ``time.perf_counter``, on one BLAS thread.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..core.checks import array, integer
from ..core.integrators import rk4_step
from .emulation import Emulation, Sensor
from .reference import Reference

#: The optional per-sample records of a result.
_OPTIONAL = ("qp_status", "iterations", "slack", "y_meas", "x_est", "disturbance_est")


@dataclass
class SimResult:
    """A closed-loop run, with what the controller reported at every sample.

    ``t`` (N,) s; ``x`` (N, n_x) the plant's state; ``u`` (N, n_u) the input computed at each sample;
    ``y``, ``r`` (N, n_y) outputs and reference; ``compute_time`` (N,) s per ``control`` call;
    ``status`` (N,) the controller's; ``meta`` how the run was made (controller, its settings,
    Ts, horizon, substeps, emulation, estimator); ``qp_status``, ``iterations``, ``slack`` and
    ``stage_times`` (seconds per stage) from the diagnostics; with an estimator ``y_meas`` (the
    encoder readings), ``x_est`` (what the controller got) and ``disturbance_est``.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    r: np.ndarray
    compute_time: np.ndarray
    status: np.ndarray
    meta: dict = field(default_factory=dict)
    qp_status: np.ndarray | None = None
    iterations: np.ndarray | None = None
    slack: np.ndarray | None = None
    stage_times: dict = field(default_factory=dict)
    y_meas: np.ndarray | None = None
    x_est: np.ndarray | None = None
    disturbance_est: np.ndarray | None = None

    def save(self, path: str | os.PathLike) -> Path:
        """Write one ``.npz`` (stage times as ``stage_time__<stage>``), atomically: the old file or the new."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = dict(t=self.t, x=self.x, u=self.u, y=self.y, r=self.r, compute_time=self.compute_time,
                      status=self.status.astype(str), meta=np.array(json.dumps(self.meta, sort_keys=True)))
        arrays.update({k: getattr(self, k) for k in _OPTIONAL if getattr(self, k) is not None})
        arrays.update({f"stage_time__{k}": v for k, v in self.stage_times.items()})
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as fh:
                np.savez(fh, **{k: (v.astype(str) if v.dtype == object else v) for k, v in arrays.items()})
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimResult:
        """Read a result written by :meth:`save`."""
        try:
            d = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable result file ({exc})") from None
        with d:
            if "meta" not in d.files:
                raise ValueError(f"{path}: not a result file (no meta)")
            return cls(**{k: d[k] for k in ("t", "x", "u", "y", "r", "compute_time", "status")},
                       meta=json.loads(str(d["meta"])), **{k: d[k] for k in _OPTIONAL if k in d.files},
                       stage_times={k.split("__", 1)[1]: d[k] for k in d.files if k.startswith("stage_time__")})


def simulate(controller, plant, reference: Reference, x0: np.ndarray | None = None, u0: np.ndarray | None = None,
             substeps: int = 2, progress: bool | None = None, warmup: int = 0, emulation: Emulation | None = None,
             estimator=None, delay_compensation: bool = False) -> SimResult:
    """Run ``controller`` in closed loop with ``plant`` on ``reference``.

    At each sample ``k`` the controller gets the state ``x^k`` (or what the emulated rig and the
    estimator make of it), the previous input and the window ``r^k ... r^{k+n_p-1}``; its input is
    held for one sample while the plant is integrated.

    Parameters
    ----------
    controller : Controller
        Its ``Ts`` must equal the reference's.
    plant : SymbolicModel
        The simulated robot (may differ from the controller's model: mismatch).
    reference : Reference
    x0, u0 : ndarray, optional
        Initial state and the input before the start (default ``plant.initial_state()``).
    substeps : int
        RK4 steps per sample.
    progress : bool, optional
        A tqdm bar (default: when stderr is a terminal).
    warmup : int
        Calls before the run (results discarded), so the timing excludes first-call costs.
    emulation : vsa.lab.emulation.Emulation, optional
        The rig's imperfections: encoder readings, noise, velocity estimates, input delay.
    estimator : vsa.lab.estimation.EKF, optional
        Between the encoders and the controller; with a disturbance state the controller's
        ``disturbance`` (``"input"``) or ``output_disturbance`` (``"output"``) is set every sample.
    delay_compensation : bool
        With an estimator and a delay: give the controller the estimate predicted over the
        expected computation delay.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> from vsa.core.slmpc import SLMPC
    >>> from vsa.lab.reference import paper_reference
    >>> m = VSAModel()
    >>> res = simulate(SLMPC(m), m, paper_reference(duration=0.1))
    >>> res.x.shape, str(res.status[0])
    ((11, 7), 'optimal')
    """
    Ts = float(controller.Ts)
    if abs(reference.Ts - Ts) > 1e-12:
        raise ValueError(f"reference: its Ts={reference.Ts} differs from the controller's {Ts}")
    substeps = integer(substeps, "substeps")
    xi, ui = plant.initial_state()
    x = array(xi if x0 is None else x0, (plant.n_x,), "x0")
    u_prev = array(ui if u0 is None else u0, (plant.n_u,), "u0")
    for _ in range(integer(warmup, "warmup", 0)):
        controller.control(x, u_prev, reference.window(0, controller.horizon))
    controller.reset()
    with threadpool_limits(limits=1, user_api="blas"):   # small matrices: many times slower multi-threaded
        return _run(controller, plant, reference, x, u_prev, substeps, progress, emulation, estimator,
                    delay_compensation)


def _run(controller, plant, reference, x, u_prev, substeps, progress, emulation, estimator,
         delay_compensation) -> SimResult:
    Ts, N, n_p = float(controller.Ts), reference.n, controller.horizon
    X, U, T = np.empty((N, plant.n_x)), np.empty((N, plant.n_u)), np.empty(N)
    status, qp_status = np.empty(N, dtype=object), np.empty(N, dtype=object)
    iterations, slack, stage_times = np.zeros(N, dtype=np.int64), np.zeros(N), {}
    steps = range(N)
    if sys.stderr.isatty() if progress is None else progress:
        from tqdm.auto import tqdm
        steps = tqdm(steps, desc=controller.name, leave=False)
    emulation = Emulation() if emulation is None else emulation
    sensor = Sensor(emulation, Ts, plant.encoders) if (emulation.active or estimator is not None) else None
    delayed = emulation.delay not in (None, 0, 0.0)
    Y = X_est = D_est = None
    if estimator is not None:
        Y, X_est = np.empty((N, len(plant.encoders))), np.empty((N, plant.n_x))
        D_est = np.empty((N, estimator.disturbance.size))
        out_map = _output_disturbance_map(estimator, plant)
    u_before, d_prev, t_prev = u_prev, 0.0, 0.0
    for k in steps:
        X[k] = x
        x_meas = x if sensor is None else sensor.measure(x)
        if estimator is not None:
            Y[k] = sensor.readings
            if k == 0:              # the rig starts at rest in a known (homed) state
                estimator.reset(x)
            elif d_prev > 0.0:      # the inputs that acted over the last sample
                estimator.predict(u_before, d_prev)
                if d_prev < Ts:
                    estimator.predict(u_prev, Ts - d_prev)
            else:
                estimator.predict(u_prev, Ts)
            estimator.update(Y[k])
            x_meas = estimator.x
            if delay_compensation and delayed:   # the input now applied acts during the coming delay
                guess = float(emulation.delay) if emulation.delay != "measured" else t_prev
                x_meas = estimator.predict_ahead(u_prev, min(max(guess, 0.0), Ts))
            X_est[k], D_est[k] = x_meas, estimator.disturbance
            if estimator.disturbance_kind == "input":
                controller.disturbance = estimator.disturbance_matrix @ estimator.disturbance
            elif estimator.disturbance_kind == "output":
                controller.output_disturbance = out_map @ estimator.disturbance
        t0 = time.perf_counter()
        u = controller.control(x_meas, u_prev, reference.window(k, n_p))
        T[k] = time.perf_counter() - t0
        U[k] = u
        diag = controller.diagnostics
        status[k], qp_status[k], iterations[k], slack[k] = diag.status, diag.qp_status, diag.iterations, diag.slack
        for name, v in diag.times.items():
            stage_times.setdefault(name, np.full(N, np.nan))[k] = v
        # the delay is the feedback phase's only, when the controller has one (the RTI)
        charged = diag.times.get("feedback", T[k])
        d = emulation.input_delay(charged, Ts) if delayed else 0.0
        t_prev = charged
        if k < N - 1:
            if d > 0.0:             # the previous input acts until the new one is computed
                n1 = max(1, int(round(substeps * d / Ts)))
                x = rk4_step(plant.f, x, u_prev, d, n1)
                if d < Ts:
                    x = rk4_step(plant.f, x, u, Ts - d, max(1, substeps - n1 + 1))
            else:
                x = rk4_step(plant.f, x, u, Ts, substeps)
            if not np.all(np.isfinite(x)):
                raise FloatingPointError(f"plant state became non-finite at t={reference.t[k]:.3f} s")
        u_before, d_prev, u_prev = u_prev, d, u
    settings = getattr(controller, "settings", None)
    meta = {"controller": controller.name, "controller_class": type(controller).__name__,
            "backend": getattr(controller, "backend", ""),
            "fallback_reason": getattr(controller, "fallback_reason", ""),
            "Ts": Ts, "horizon": int(n_p), "substeps": int(substeps), "N": int(N),
            "settings": dataclasses.asdict(settings) if dataclasses.is_dataclass(settings) else None}
    if emulation.active:
        meta["emulation"] = dataclasses.asdict(emulation)
    if estimator is not None:
        meta["estimator"] = {"type": type(estimator).__name__, "disturbance": estimator.disturbance_kind,
                             "delay_compensation": bool(delay_compensation and delayed)}
    return SimResult(t=reference.t.copy(), x=X, u=U, y=plant.output(X), r=reference.r, compute_time=T,
                     status=status.astype(str), meta=json.loads(json.dumps(meta)), qp_status=qp_status.astype(str),
                     iterations=iterations, slack=slack, stage_times=stage_times, y_meas=Y, x_est=X_est,
                     disturbance_est=D_est)


def _output_disturbance_map(estimator, plant) -> np.ndarray:
    """(n_y, n_d): how an estimated offset on the readings offsets the outputs (by the encoders' names)."""
    Mo = np.asarray(estimator.output_disturbance_matrix, float)
    names = [e.name for e in plant.encoders]
    out = np.zeros((plant.n_y, Mo.shape[1]))
    for i, name in enumerate(plant.output_names):
        if name in names:
            out[i] = Mo[names.index(name)]
    return out
