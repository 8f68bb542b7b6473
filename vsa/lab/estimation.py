"""State estimation from the encoders: an extended Kalman filter on the SLMPC's own linearization.

Book chapter: ``book/11b_estimation.ipynb``.

The paper's robot measures positions only; :class:`EKF` estimates the full state from the
encoder angles (rad, in the order of ``model.encoders``). Its prediction is the controller's model
path, one :func:`~vsa.core.linearize.linearize` and one exact :func:`~vsa.core.discretize.discretize`
of the augmented model. The filter state ``x_aug`` (``n_aug = n_x + n_a + n_d``) is ``[x | encoder
angles that are not states (VSA: zeta1' = dzeta1) | disturbances]``: ``disturbance="input"`` a
constant (random-walk) torque on the link joint, ``x' = F(x, u) + B_d d``, ``"output"`` an offset
on the link reading.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv

from ..core.checks import array, choice, integer, nonnegative, positive
from ..core.controller import settings_with
from ..core.discretize import discretize
from ..core.integrators import rk4_step
from ..core.linearize import linearize
from .emulation import encoder_counts

#: Default random-walk step of the disturbance per sample: N m ("input") or rad ("output").
DEFAULT_DISTURBANCE_STD = {"input": 5e-4, "output": 5e-5}

#: Standard deviation (rad) assumed for a reading taken as exact (no counts, no noise): the
#: update needs a variance > 0; 1 µrad is far below one count of any encoder of the rig (0.16 mrad).
EXACT_READING_STD = 1e-6

#: Largest normalized innovation squared (NIS) of an accepted reading: beyond it (1e300, a glitch) a
#: reading is rejected as lost. A consistent filter's NIS is chi-square with 4 degrees of freedom (the
#: paper's emulated loop: at most 18); under model error it is not: on chapter 11b's 100 plants with
#: 20 % parameter errors it reaches 1.03e4 in runs that track, 7.5e9 in runs that lose the link.
#: Rejecting valid readings locks the filter out, so the gate sits far above: 1e6 standard deviations.
NIS_GATE = 1e12


def _stds(value, name: str) -> float | tuple[float, ...]:
    """A standard deviation >= 0, or a tuple of them (one per channel)."""
    return nonnegative(value, name) if np.ndim(value) == 0 else tuple(
        nonnegative(v, f"{name}[{i}]") for i, v in enumerate(np.asarray(value, dtype=object)))


@dataclass(frozen=True)
class EKFSettings:
    """The options of :class:`EKF`; each std is one number or one per channel.

    Parameters
    ----------
    disturbance : {None, "input", "output"}
        Disturbance states: none, a link-joint torque (N m), an offset on the link reading (rad).
    counts_per_rev : dict or None
        Encoder counts per revolution by name: such a reading has the variance ``q^2 / 12``. A
        reading not counted (``None``: all) is taken as exact: variance ``noise_std^2``, at least
        ``EXACT_READING_STD^2``, no offset.
    noise_std, current_std, accel_std : float or sequence of floats
        White noise on the readings (rad); on each input (A), held over a sample like the input;
        model error on the acceleration of each encoder's velocity (rad/s^2).
    quantization : {"floor", "round"}
        How counted readings are made: ``floor`` (as :class:`vsa.lab.emulation.Sensor` reads: the
        filter adds half a count) or ``round``.
    disturbance_std : float, sequence of floats or None
        Random-walk step of the disturbance per sample; default :data:`DEFAULT_DISTURBANCE_STD`.
    propagation : {"affine", "rk4"}
        The mean by the discretized affine model (free) or one RK4 step of ``model.f`` (+30 % time).
    """

    disturbance: str | None = None
    counts_per_rev: dict | None = None
    noise_std: float | tuple = 0.0
    quantization: str = "floor"
    current_std: float | tuple = 0.01
    accel_std: float | tuple = 0.5
    disturbance_std: float | tuple | None = None
    propagation: str = "affine"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        choice(self.disturbance, (None, "input", "output"), "disturbance")
        choice(self.quantization, ("floor", "round"), "quantization")
        choice(self.propagation, ("affine", "rk4"), "propagation")
        set_(self, "counts_per_rev", encoder_counts(self.counts_per_rev))
        for name in ("noise_std", "current_std", "accel_std", "disturbance_std"):
            if getattr(self, name) is not None:
                set_(self, name, _stds(getattr(self, name), name))


def quantization_variance(counts_per_rev: int) -> float:
    """``(2 pi / cpr)^2 / 12`` (rad^2): the variance of a reading error uniform over one count."""
    return float((2.0 * np.pi / integer(counts_per_rev, "counts_per_rev")) ** 2 / 12.0)


def link_torque_matrix(model) -> np.ndarray:
    """How a torque on the link joint enters ``x'``: ``M^{-1} [1, 0, ...]'``, shape (n_x, 1), 1/(kg m^2).

    ``M`` is the model's inertia matrix (``model.symbols["M"]``, eq. 23); its coordinates are the
    first encoders (VSA: ``psi1``, ``zeta1``), whose velocity states get the accelerations.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> B = link_torque_matrix(VSAModel()); B.shape, bool(B[1, 0] > 0)
    ((7, 1), True)
    """
    if "M" not in model.symbols:
        raise ValueError("disturbance_matrix: the model has no inertia matrix symbols['M']; pass one")
    M = np.array(model.symbols["M"].subs(model.params_subs()).evalf(), dtype=float)
    Bd = np.zeros((model.n_x, 1))
    Bd[[e.velocity_index for e in model.encoders[:len(M)]], 0] = np.linalg.solve(M, np.eye(len(M))[:, 0])
    return Bd


class EKF:
    """Extended Kalman filter on the encoder readings, with optional disturbance states.

    **Prediction** over ``dt``, the input held: ``x <- A_d x + B_d u + K_d`` (``"affine"``: the
    SLMPC's one-step prediction; on the paper's loop its largest one-sample error is 3e-6 rad,
    1.4e-3 rad/s, 2 % of the process noise) and ``P <- A_d P A_d' + Q_d`` (:meth:`process_noise`).
    **Update**: Kalman gain from ``S = H P H' + R``, Joseph form. A reading missing or not finite is
    lost (``"lost_measurement"``), one whose NIS exceeds :data:`NIS_GATE` rejected (``"outlier"``).

    Parameters
    ----------
    model, Ts : SymbolicModel, float
        The controller's model, with ``encoders``, and the sampling time (s).
    settings, **overrides : EKFSettings, optional
        Default ``EKFSettings()``; the overrides change its fields.
    disturbance_matrix : array_like, optional
        ``"input"``: (n_x, n_d), how the disturbance enters ``x'`` (default :func:`link_torque_matrix`);
        ``"output"``: (n_meas, n_d) on the readings (default 1 on the first output's encoder).
    x0, P0 : array_like, optional
        Initial estimate and covariance (:meth:`reset`; default zeros and :meth:`default_P0`).

    Attributes
    ----------
    R, H : ndarray
        Measurement covariance (n_meas, n_meas), rad^2, and matrix (n_meas, n_aug).
    nis, flags : float, tuple of str
        The last update's normalized innovation squared (``nan`` if lost) and what happened:
        ``()``, ``("lost_measurement",)`` or ``("outlier",)`` (then the filter predicted only).

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> ekf = EKF(m, 0.01, disturbance="input", x0=x0)
    >>> y = np.array([x0[0], 0.0, x0[3], x0[4]])   # encoder angles psi1, zeta1, theta1, theta2
    >>> ekf.step(y, u0).shape, ekf.disturbance.shape, ekf.flags
    ((7,), (1,), ())
    >>> _ = ekf.step(y + [1e300, 0, 0, 0], u0); ekf.flags     # a glitch: rejected
    ('outlier',)
    """

    def __init__(self, model, Ts: float, settings: EKFSettings | None = None, *, disturbance_matrix=None,
                 x0=None, P0=None, **overrides) -> None:
        self.settings = s = settings_with(settings, EKFSettings, overrides)
        self.model, self.Ts = model, positive(Ts, "Ts", "s")
        self.disturbance_kind, self.propagation = s.disturbance, s.propagation
        self.encoders = enc = tuple(model.encoders)
        names, extra = [e.name for e in enc], [e for e in enc if e.angle_index is None]
        n_x, n_u, n_a, n_meas = model.n_x, model.n_u, len(extra), len(enc)
        if disturbance_matrix is not None:
            if s.disturbance is None:
                raise ValueError("disturbance_matrix needs disturbance='input' or 'output'")
            W = _matrix(disturbance_matrix, n_x if s.disturbance == "input" else n_meas)
        elif s.disturbance == "input":
            W = link_torque_matrix(model)
        elif s.disturbance == "output":           # 1 on the encoder of the first output (the link angle)
            link = int(np.argmax(np.abs(model.C[0])))
            W = np.eye(n_meas)[:, [next((i for i, e in enumerate(enc) if e.angle_index == link), 0)]]
        else:
            W = np.zeros((n_x, 0))
        n_d = W.shape[1]
        self.n_x, self.n_u, self.n_a, self.n_d, self.n_meas = n_x, n_u, n_a, n_d, n_meas
        self.n_aug = n_aug = n_x + n_a + n_d
        #: (n_x, n_d) and (n_meas, n_d): ``x' = F(x, u) + disturbance_matrix d``, ``y + output_disturbance_matrix d``
        self.disturbance_matrix = W if s.disturbance == "input" else np.zeros((n_x, n_d))
        self.output_disturbance_matrix = W if s.disturbance == "output" else np.zeros((n_meas, n_d))
        self.aug_names = (tuple(model.state_names) + tuple(e.name for e in extra)
                          + tuple(f"d{j}" if n_d > 1 else "d" for j in range(n_d)))
        # the augmented continuous model's constant blocks
        self._A, self._B, self._K = np.zeros((n_aug, n_aug)), np.zeros((n_aug, n_u)), np.zeros(n_aug)
        for j, e in enumerate(extra):
            self._A[n_x + j, e.velocity_index] = 1.0                 # zeta1' = dzeta1
        self._A[:n_x, n_x + n_a:] = self.disturbance_matrix
        self.H = np.zeros((n_meas, n_aug))
        for i, e in enumerate(enc):
            self.H[i, e.angle_index if e.angle_index is not None else n_x + extra.index(e)] = 1.0
        self.H[:, n_x + n_a:] = self.output_disturbance_matrix
        # measurement noise: quantization (floor: read the middle of the count) and white noise
        cpr = s.counts_per_rev or {}
        unknown = sorted(set(cpr) - set(names))
        if unknown:
            raise ValueError(f"counts_per_rev: unknown encoder(s) {unknown}; the encoders are {names}")
        self.noise_std = _channels(s.noise_std, n_meas, "noise_std")
        var = self.noise_std**2 + [quantization_variance(cpr[n]) if n in cpr else 0.0 for n in names]
        self.R = np.diag(np.maximum(var, EXACT_READING_STD**2))
        self._y_offset = np.array([np.pi / cpr[n] if n in cpr and s.quantization == "floor" else 0.0
                                   for n in names])
        # process noise: inputs, velocity increments, disturbance random walk
        self.current_std = _channels(s.current_std, n_u, "current_std")
        self.accel_std = _channels(s.accel_std, n_meas, "accel_std")
        self.disturbance_std = _channels(DEFAULT_DISTURBANCE_STD.get(s.disturbance, 0.0) if s.disturbance_std
                                         is None else s.disturbance_std, n_d, "disturbance_std")
        self._q_diag = np.zeros(n_aug)
        np.add.at(self._q_diag, [e.velocity_index for e in enc] + list(range(n_x + n_a, n_aug)),
                  np.concatenate([(self.accel_std * self.Ts) ** 2, self.disturbance_std ** 2]))
        self._I = np.eye(n_aug)
        self.reset(np.zeros(n_x) if x0 is None else x0, P0)

    x = property(lambda self: self._z[:self.n_x].copy(), doc="State estimate (n_x,).")
    x_aug = property(lambda self: self._z.copy(), doc="Filter state ``[x, extra angles, disturbances]``.")
    P = property(lambda self: self._P.copy(), doc="Covariance of :attr:`x_aug` (n_aug, n_aug).")
    disturbance = property(lambda self: self._z[self.n_x + self.n_a:].copy(),
                           doc="Disturbance estimate (n_d,): N m (``input``) or rad (``output``).")

    def default_P0(self) -> np.ndarray:
        """The diagonal initial covariance (n_aug, n_aug): the rig starts at rest in a known state.

        10 R_ii on each measured angle, 1e-4 on the other states (velocities: 0.01 rad/s), (0.2 N m)^2
        or (0.02 rad)^2 on the disturbances.
        """
        d, k = np.full(self.n_aug, 1e-4), self.n_x + self.n_a
        for i in range(self.n_meas):
            d[:k][self.H[i, :k] != 0] = 10 * self.R[i, i]
        d[k:] = 0.2 ** 2 if self.disturbance_kind == "input" else 0.02 ** 2
        return np.diag(d)

    def reset(self, x0, P0=None) -> None:
        """Restart from ``x0``, (n_x,) (extra angles and disturbances 0) or (n_aug,), and covariance ``P0``.

        ``P0``: (n_aug, n_aug) symmetric positive semidefinite or its diagonal (n_aug,); default
        :meth:`default_P0`.
        """
        z = np.asarray(x0, dtype=float)
        z = array(np.r_[z, np.zeros(self.n_a + self.n_d)] if z.shape == (self.n_x,) else z, (self.n_aug,), "x0")
        P = self.default_P0() if P0 is None else np.asarray(P0, dtype=float)
        P = array(np.diag(P) if P.shape == (self.n_aug,) else P, (self.n_aug, self.n_aug), "P0").copy()
        if not np.allclose(P, P.T, rtol=1e-10, atol=0) or min(np.linalg.eigvalsh(P)) < -1e-12 * P.max():
            raise ValueError("P0 must be symmetric positive semidefinite")
        self._z, self._P = z.copy(), P
        self.nis, self.flags = float("nan"), ()

    def process_noise(self, B_d: np.ndarray, dt: float) -> np.ndarray:
        """``Q_d`` (n_aug, n_aug) of a prediction over ``dt`` (s) with the augmented ``B_d`` (n_aug, n_u).

        ``B_d diag(current_std^2) B_d'`` (input noise, held like the input), plus ``(accel_std Ts)^2
        dt / Ts`` on each encoder's velocity and ``disturbance_std^2 dt / Ts`` on the diagonal.
        """
        Q = (B_d * self.current_std**2) @ B_d.T
        Q[np.diag_indices(self.n_aug)] += self._q_diag * (dt / self.Ts)
        return Q

    def _f_aug(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Nonlinear right-hand side of the filter state (``propagation="rk4"``)."""
        n_x, k = self.n_x, self.n_x + self.n_a
        xdot = self.model.f(z[:n_x], u) + self.disturbance_matrix @ z[k:]
        return np.concatenate([xdot, self._A[n_x:k, :n_x] @ z[:n_x], np.zeros(self.n_d)])

    def _predict(self, u: np.ndarray, dt: float) -> None:
        z, n_x = self._z, self.n_x
        lin = linearize(self.model, z[:n_x], u)
        self._A[:n_x, :n_x], self._B[:n_x], self._K[:n_x] = lin.A_c, lin.B_c, lin.K
        A_d, B_d, K_d = discretize(self._A, self._B, self._K, dt)
        self._z = A_d @ z + B_d @ u + K_d if self.propagation == "affine" else rk4_step(self._f_aug, z, u, dt)
        P = A_d @ self._P @ A_d.T + self.process_noise(B_d, dt)
        self._P = 0.5 * (P + P.T)

    def _dt(self, dt: float, name: str, zero: bool) -> float:
        if (nonnegative(dt, name) if zero else positive(dt, name, "s")) > self.Ts * (1 + 1e-9):
            raise ValueError(f"{name} must be at most Ts = {self.Ts} s, got {dt}")
        return float(dt)

    def predict(self, u, dt: float | None = None) -> np.ndarray:
        """Time update over ``dt`` (s, ``0 < dt <= Ts``, default ``Ts``) with ``u`` (n_u,) held; the estimate.

        Split a sample into pieces for an input that changed inside it (a computation delay).
        """
        dt = self.Ts if dt is None else self._dt(dt, "dt", zero=False)
        self._predict(array(u, (self.n_u,), "u"), dt)
        return self.x

    def _y(self, y) -> np.ndarray | None:
        if y is not None and np.shape(y) != (self.n_meas,):
            raise ValueError(f"y must have shape ({self.n_meas},) (the encoders "
                             f"{[e.name for e in self.encoders]}), got {np.shape(y)}")
        return None if y is None else np.asarray(y, dtype=float)

    def update(self, y) -> np.ndarray:
        """Measurement update with the encoder angles ``y`` (n_meas,) rad or ``None``; the estimate (n_x,)."""
        self._update(self._y(y))
        return self.x

    def _update(self, y: np.ndarray | None) -> None:
        self.nis, self.flags = float("nan"), ("lost_measurement",)
        if y is None or not np.all(np.isfinite(y)):
            return
        H, P, R = self.H, self._P, self.R
        nu, HP = y + self._y_offset - H @ self._z, H @ P
        S = HP @ H.T + R
        rhs = np.column_stack([HP, nu])
        _, sol, info = dposv(S, rhs)                      # S^-1 [H P, nu] (Cholesky)
        if info != 0:                                     # not positive definite: a general solve
            sol = np.linalg.solve(S, rhs)
        with np.errstate(all="ignore"):                   # an absurd reading may overflow
            self.nis = float(nu @ sol[:, -1])
        if not self.nis <= NIS_GATE:
            self.flags = ("outlier",)
            return
        Kt = sol[:, :-1]                                  # K' = S^-1 H P
        self._z = self._z + Kt.T @ nu
        IKH = self._I - Kt.T @ H
        P = IKH @ P @ IKH.T + Kt.T @ R @ Kt               # Joseph form
        self._P = 0.5 * (P + P.T)
        self.flags = ()

    def step(self, y, u) -> np.ndarray:
        """One sample: :meth:`predict` over ``Ts`` with ``u``, :meth:`update` with ``y``; the estimate."""
        y = self._y(y)                          # checked before the filter changes
        self.predict(u)
        self._update(y)
        return self.x

    def predict_ahead(self, u, delay: float) -> np.ndarray:
        """The estimate (n_x,) predicted ``delay`` s (``0 ... Ts``) ahead with ``u``; the filter is unchanged.

        Delay compensation: ``u`` still acts while the controller computes. One RK4 step of the
        nonlinear model (with the input disturbance), accurate to about 1e-6 over one sample.
        """
        u, delay = array(u, (self.n_u,), "u"), self._dt(delay, "delay", zero=True)
        push = self.disturbance_matrix @ self.disturbance
        return self.x if delay == 0.0 else rk4_step(lambda x, u: self.model.f(x, u) + push, self.x, u, delay)


def _matrix(value, rows: int) -> np.ndarray:
    """``disturbance_matrix`` as a finite (rows, n_d) array (a vector is one column)."""
    a = np.atleast_2d(np.asarray(value, dtype=float).T).T
    return array(a, (rows, max(a.shape[-1], 1)), "disturbance_matrix")


def _channels(value, n: int, name: str) -> np.ndarray:
    """A std (one number or ``n``) as an (n,) array."""
    a = np.full(n, value, dtype=float) if np.ndim(value) == 0 else np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must be a number or have {n} entries, got {len(value)}")
    return a
