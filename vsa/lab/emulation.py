"""Experiment emulation: what a real rig adds to a perfect simulation (encoders, noise, delay).

Book chapter: ``book/11_emulation.ipynb``.

The paper's numbers come from a real robot whose encoder resolution, noise and computation
delay it does not report. :class:`Emulation` switches on, each separately and seeded: encoder
quantization (positions read as whole counts of an incremental encoder; which angles are
measured is the plant model's ``encoders`` metadata), white noise on the read positions,
velocities from backward differences of the read positions (optionally low-pass filtered), and
an input delay (the controller's measured computation time, or a given one). Model mismatch is
not a sensor effect: give :func:`vsa.lab.simulate.simulate` a plant with other parameters.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..core.checks import array, choice, integer, nonnegative, positive
from ..core.model import Encoder

#: A plausible encoder set for the rig, counts per revolution of the measured shaft (x4
#: quadrature): link 2000 lines (8000 counts), wheel motor 500 lines (2000), actuators 500-line
#: motor encoders behind 20.25:1 gearboxes (40500 per output turn). Keys: ``VSAModel.encoders``.
RIG_ENCODERS = {"psi1": 8000, "zeta1": 2000, "theta1": 40500, "theta2": 40500}


def encoder_counts(counts_per_rev) -> dict | None:
    """``counts_per_rev`` checked and copied: ``None`` or ``{encoder name: counts per revolution >= 1}``."""
    if counts_per_rev is not None and not isinstance(counts_per_rev, Mapping):
        raise ValueError(f"counts_per_rev must be a dict {{name: counts}} or None, got {counts_per_rev!r}")
    return None if counts_per_rev is None else {str(k): integer(v, f"counts_per_rev[{k!r}]")
                                                for k, v in counts_per_rev.items()}


@dataclass(frozen=True)
class Emulation:
    """Switchable, seeded imperfections of the experiment; the defaults switch everything off.

    Parameters
    ----------
    counts_per_rev : dict or None
        Counts per revolution by encoder name (:class:`Sensor` checks the names); ``None``: exact.
    noise_std : float
        White noise added to each read position (rad).
    velocity : {"true", "difference"}
        Velocities given to the controller: the plant's, or backward differences of the readings.
    velocity_tau : float
        Time constant of a first-order low-pass on the differenced velocities (s); 0: none.
    delay : None, float or "measured"
        Input delay: none, a fixed one (s, clipped to one sample), or the measured computation time.
    seed : int
        Seed of the noise.

    Examples
    --------
    >>> Emulation(counts_per_rev=RIG_ENCODERS, delay="measured").active, Emulation().active
    (True, False)
    """

    counts_per_rev: dict | None = None
    noise_std: float = 0.0
    velocity: str = "true"
    velocity_tau: float = 0.0
    delay: float | str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "counts_per_rev", encoder_counts(self.counts_per_rev))
        set_(self, "noise_std", nonnegative(self.noise_std, "noise_std"))
        choice(self.velocity, ("true", "difference"), "velocity")
        set_(self, "velocity_tau", nonnegative(self.velocity_tau, "velocity_tau"))
        if isinstance(self.delay, str):
            choice(self.delay, ("measured",), "delay")
        elif self.delay is not None:
            set_(self, "delay", nonnegative(self.delay, "delay"))
        set_(self, "seed", integer(self.seed, "seed", 0))

    @property
    def active(self) -> bool:
        """Whether any imperfection is switched on."""
        return (self.counts_per_rev is not None or self.noise_std > 0 or self.velocity != "true"
                or self.delay not in (None, 0.0))

    def input_delay(self, compute_time: float, Ts: float) -> float:
        """Seconds before the new input acts, in ``[0, Ts]``, for this sample's computation time (s).

        Examples
        --------
        >>> Emulation(delay="measured").input_delay(0.004, 0.01), Emulation(delay=0.5).input_delay(0.0, 0.01)
        (0.004, 0.01)
        """
        if self.delay is None:
            return 0.0
        d = compute_time if self.delay == "measured" else self.delay
        return float(min(max(d, 0.0), Ts))


class Sensor:
    """Turns the plant's true states into what the controller measures, sample by sample.

    Each encoder's angle is noised and quantized (``floor(angle / q) q``, ``q = 2 pi / counts``)
    and, with ``velocity="difference"``, its velocity state replaced by the backward difference of
    the readings. An angle that is not a state (``angle_index=None``: the wheel's ``zeta1``) is
    integrated from its velocity by the trapezoidal rule. States no encoder covers pass through.

    ``encoders`` (sequence of :class:`~vsa.core.model.Encoder`) are normally the plant model's;
    ``Ts`` is the sampling time (s). :attr:`readings` (n_encoders,) holds the angles (rad) read at
    the last :meth:`measure`, in the order of ``encoders``.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> s = Sensor(Emulation(counts_per_rev={"psi1": 8000}), 0.01, VSAModel.encoders)
    >>> x = np.zeros(7); x[0] = 1e-4
    >>> float(s.measure(x)[0])     # below one count (7.9e-4 rad): reads 0
    0.0
    """

    def __init__(self, emulation: Emulation, Ts: float, encoders: Sequence[Encoder]) -> None:
        names = [e.name for e in encoders]
        unknown = sorted(set(emulation.counts_per_rev or {}) - set(names))
        if unknown:
            raise ValueError(f"counts_per_rev: unknown encoder(s) {unknown}; this model's encoders are "
                             f"{tuple(names)}")
        self.e, self.Ts, self.encoders = emulation, positive(Ts, "Ts", "s"), tuple(encoders)
        self.rng = np.random.default_rng(emulation.seed)
        self._prev_read: dict[str, float] | None = None
        self._vel: dict[str, float] = {}
        self._angle: dict[str, float] = {}
        self._prev_x: np.ndarray | None = None
        self.readings = np.full(len(self.encoders), np.nan)

    def _read(self, name: str, angle: float) -> float:
        if self.e.noise_std > 0:
            angle = angle + self.rng.normal(0.0, self.e.noise_std)
        cpr = (self.e.counts_per_rev or {}).get(name)
        if cpr:
            q = 2 * np.pi / cpr
            angle = np.floor(angle / q) * q
        return float(angle)

    def measure(self, x: np.ndarray) -> np.ndarray:
        """The measured state (n_x,) for the true state ``x`` (n_x,) of the current sample."""
        x = np.asarray(x, dtype=float)
        out, reads = x.copy(), {}
        for enc in self.encoders:
            if enc.angle_index is None:       # not a state: integrate its velocity
                angle = self._angle.get(enc.name, 0.0)
                if self._prev_x is not None:
                    angle += 0.5 * self.Ts * (self._prev_x[enc.velocity_index] + x[enc.velocity_index])
                self._angle[enc.name] = angle
            else:
                angle = x[enc.angle_index]
            reads[enc.name] = self._read(enc.name, angle)
            if enc.angle_index is not None:
                out[enc.angle_index] = reads[enc.name]
        if self.e.velocity == "difference":
            a = 1.0 if self.e.velocity_tau == 0 else self.Ts / (self.e.velocity_tau + self.Ts)
            for enc in self.encoders:
                if self._prev_read is None:   # first sample: the rig starts at rest and knows it
                    v = x[enc.velocity_index]
                else:
                    raw = (reads[enc.name] - self._prev_read[enc.name]) / self.Ts
                    v = self._vel[enc.name] + a * (raw - self._vel[enc.name])
                self._vel[enc.name] = out[enc.velocity_index] = v
        self._prev_read, self._prev_x = reads, x
        self.readings = np.array([reads[e.name] for e in self.encoders])
        return out


class DisturbedPlant:
    """A plant with a constant additive disturbance, ``x' = F(x, u) + w``; everything else is ``model``'s.

    A constant torque ``tau`` on the link joint is ``w = link_torque_matrix(model) @ [tau]``
    (:func:`vsa.lab.estimation.link_torque_matrix`), the model error offset-free tracking removes.

    Examples
    --------
    >>> from vsa.core.model import VSAModel
    >>> m = VSAModel(); x0, u0 = m.initial_state()
    >>> float((DisturbedPlant(m, np.r_[0.0, 1.0, np.zeros(5)]).f(x0, u0) - m.f(x0, u0))[1])
    1.0
    """

    def __init__(self, model, w) -> None:
        self.model, self.w = model, array(w, (model.n_x,), "w")

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The disturbed right-hand side ``F(x, u) + w`` (n_x,)."""
        return self.model.f(x, u) + self.w

    def __getattr__(self, name: str):
        return getattr(self.model, name)
