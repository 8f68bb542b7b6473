"""Sampled output references, and the 16 s link-position reference of the experiment (Sec. III-B).

Book chapter: ``book/06_closed_loop.ipynb``.

The paper gives only the ingredients of its reference -- large and small steps, ramps and
sinusoids, 1601 samples at Ts = 10 ms, the velocity by numerical differentiation -- not the
trajectory. Ours (:data:`PAPER_SEGMENTS`) stays within +-25 deg of the hanging position
psi1 = -90 deg, where the springs can hold the link against gravity inside the compression
bounds (chapter 6 shows why).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.checks import array, positive

#: Segments of the paper reference: (start s, kind, parameters), angles in degrees.
PAPER_SEGMENTS = (
    (0.0, "hold", -90.0),                    # rest, hanging
    (1.0, "hold", -70.0),                    # large step +20 deg
    (3.0, "hold", -65.0),                    # small step +5 deg
    (4.0, "ramp", (-65.0, -110.0, 2.0)),     # ramp -45 deg in 2 s
    (6.0, "hold", -110.0),
    (7.0, "hold", -100.0),                   # step +10 deg
    (8.0, "sine", (-100.0, 15.0, 0.5)),      # -100 + 15 sin(2 pi 0.5 Hz (t - 8 s)), two periods
    (12.0, "ramp", (-100.0, -80.0, 2.0)),    # ramp +20 deg in 2 s
    (14.0, "hold", -95.0),                   # large step -15 deg
    (15.0, "hold", -90.0),                   # small step +5 deg
)

#: Longest reference accepted (samples): 28 h at 10 ms.
MAX_SAMPLES = 10**7


@dataclass(frozen=True)
class Reference:
    """A sampled reference for the outputs: ``r`` (n, n_y) at the times ``t`` (n,), spaced ``Ts`` seconds.

    Past the end, :meth:`window` holds the last row with the columns ``rates`` (velocities) zero.

    Examples
    --------
    >>> ref = Reference.from_positions(np.arange(3) * 0.1, [[0.0, 0.1, 0.2]], 0.1)
    >>> ref.r.round(12).tolist()
    [[0.0, 1.0], [0.1, 1.0], [0.2, 1.0]]
    >>> ref.window(2, 2).round(12).tolist()
    [[0.2, 1.0], [0.2, 0.0]]
    """

    t: np.ndarray
    r: np.ndarray
    Ts: float
    rates: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        Ts = positive(self.Ts, "Ts", "s")
        t = array(self.t, (np.size(self.t),), "t")
        if not 1 <= t.size <= MAX_SAMPLES:
            raise ValueError(f"t must have 1 to {MAX_SAMPLES} samples, got {t.size}")
        if t.size > 1 and np.max(np.abs(np.diff(t) - Ts)) > 1e-9 * max(1.0, abs(t[-1])):
            raise ValueError(f"t must be increasing in steps of Ts = {Ts:g} s")
        if np.ndim(self.r) != 2 or np.shape(self.r)[0] != t.size:
            raise ValueError(f"r must have shape (len(t), n_y) = ({t.size}, n_y), got {np.shape(self.r)}")
        r = array(self.r, np.shape(self.r), "r")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "Ts", Ts)

    @classmethod
    def from_positions(cls, t: np.ndarray, positions, Ts: float) -> Reference:
        """``r = [q_1, q_1', q_2, q_2', ...]`` from position rows (n_q, n), velocities by ``numpy.gradient``."""
        cols = []
        for q in np.atleast_2d(np.asarray(positions, dtype=float)):
            cols += [q, np.gradient(q, Ts) if q.size > 1 else np.zeros_like(q)]
        return cls(t=t, r=np.column_stack(cols), Ts=Ts, rates=tuple(range(1, len(cols), 2)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.t.size

    def window(self, k: int, horizon: int) -> np.ndarray:
        """The reference at samples ``k ... k+horizon-1``, shape (horizon, n_y)."""
        idx = np.arange(k, k + horizon)
        out = self.r[np.minimum(idx, self.n - 1)]
        if self.rates and idx[-1] >= self.n:
            out[np.ix_(idx >= self.n, self.rates)] = 0.0
        return out

    def truncated(self, duration: float) -> Reference:
        """The first ``duration`` seconds (the book's fast mode)."""
        n = int(round(positive(duration, "duration", "s") / self.Ts)) + 1
        return Reference(self.t[:n], self.r[:n], self.Ts, self.rates)


def piecewise_deg(t: np.ndarray, segments: tuple, ramp: str = "linear") -> np.ndarray:
    """Angles (deg) at times ``t`` from ``(start, kind, parameters)`` segments.

    Kinds: ``"hold"`` (angle), ``"ramp"`` (from, to, duration s; ``ramp="smooth"``: minimum jerk)
    and ``"sine"`` (centre, amplitude, frequency Hz).
    """
    out = np.empty_like(t)
    starts = [s[0] for s in segments] + [np.inf]
    for (t0, kind, par), t1 in zip(segments, starts[1:]):
        sel = (t >= t0) & (t < t1)
        tt = t[sel] - t0
        if kind == "hold":
            out[sel] = par
        elif kind == "ramp":
            a, b, dur = par
            s = np.clip(tt / dur, 0.0, 1.0)
            out[sel] = a + (b - a) * (s if ramp == "linear" else 10 * s**3 - 15 * s**4 + 6 * s**5)
        elif kind == "sine":
            c, amp, freq = par
            out[sel] = c + amp * np.sin(2 * np.pi * freq * tt)
        else:
            raise ValueError(f"segments: unknown kind {kind!r}")
    return out


def paper_reference(Ts: float = 0.01, duration: float = 16.0) -> Reference:
    """The 16 s reference of the reproduction (:data:`PAPER_SEGMENTS`): ``r = [psi1, dpsi1]`` (rad, rad/s).

    Examples
    --------
    >>> ref = paper_reference()
    >>> ref.n, float(np.rad2deg(ref.r[0, 0]))
    (1601, -90.0)
    """
    Ts, duration = positive(Ts, "Ts", "s"), positive(duration, "duration", "s")
    if not Ts <= duration <= MAX_SAMPLES * Ts:
        raise ValueError(f"duration must be between Ts = {Ts:g} s and {MAX_SAMPLES:g} samples, got {duration:g} s")
    n = int(round(duration / Ts)) + 1
    t = np.arange(n) * Ts
    return Reference.from_positions(t, [np.deg2rad(piecewise_deg(t, PAPER_SEGMENTS))], Ts)
