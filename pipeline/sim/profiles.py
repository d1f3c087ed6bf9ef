"""Smooth scalar time profiles (C² or better), evaluable at any time, vectorised.

Every motion of the simulator is built from these so that orientation and position can be evaluated
at arbitrary times (the simulator differentiates them numerically with a small step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

FloatArray = NDArray[np.float64]


def smootherstep(x: ArrayLike) -> FloatArray:
    """Quintic 6x⁵ − 15x⁴ + 10x³ on x clipped to [0, 1]: 0 → 1 with zero 1st and 2nd derivatives at ends."""
    u = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def window(
    t: ArrayLike, start: float, rise: float, stop: float | None = None, fall: float = 1.0
) -> FloatArray:
    """0 before ``start``, smootherstep up to 1 over ``rise`` s; to 0 over ``fall`` s ending at ``stop``."""
    tt = np.asarray(t, dtype=np.float64)
    w = smootherstep((tt - start) / rise)
    if stop is not None:
        w = w * (1.0 - smootherstep((tt - (stop - fall)) / fall))
    return w


@dataclass(frozen=True, slots=True)
class KnotProfile:
    """Piecewise smootherstep between knots: value ``values[i]`` at ``times[i]``, at rest at every knot.

    Attributes:
        times: (K,) s, non-decreasing (two knots at one time make a step).
        values: (K,) any unit; constant before the first and after the last knot.
    """

    times: FloatArray
    values: FloatArray

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        if self.times.shape[0] == 1:
            return np.full(tt.shape, self.values[0])
        i = np.clip(np.searchsorted(self.times, tt, side="right") - 1, 0, self.times.shape[0] - 2)
        t0, t1 = self.times[i], self.times[i + 1]
        v0, v1 = self.values[i], self.values[i + 1]
        # a zero-length segment (two knots at one time: no still period before the first move) is
        # a step, already taken
        span = t1 - t0
        x = np.divide(tt - t0, span, out=np.ones_like(tt * span), where=span > 0)
        return v0 + (v1 - v0) * smootherstep(x)


@dataclass(frozen=True, slots=True)
class SineSum:
    """Σ a_j sin(2π f_j t + φ_j).

    Attributes:
        amps: (J,) any unit; freqs: (J,) Hz; phases: (J,) rad.
    """

    amps: FloatArray
    freqs: FloatArray
    phases: FloatArray

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=np.float64)
        arg = 2.0 * np.pi * tt[..., None] * self.freqs + self.phases
        return np.asarray(np.sin(arg) @ self.amps, dtype=np.float64)

    @staticmethod
    def random(rng: np.random.Generator, *, n: int, f_lo: float, f_hi: float, peak: float) -> SineSum:
        """``n`` random tones in [f_lo, f_hi] Hz, amplitudes scaled so that Σ|a_j| = ``peak``."""
        amps = rng.uniform(0.3, 1.0, n)
        return SineSum(
            amps=amps * (peak / amps.sum()),
            freqs=rng.uniform(f_lo, f_hi, n),
            phases=rng.uniform(0.0, 2.0 * np.pi, n),
        )


@dataclass(frozen=True, slots=True)
class PeriodicCurve:
    """A C² periodic cubic spline through key points of one cycle, phase in cycles (period 1)."""

    spline: CubicSpline

    @staticmethod
    def through(phases: ArrayLike, values: ArrayLike) -> PeriodicCurve:
        """Key points (phase in [0, 1), value); the curve closes at phase 1 with the value at phase 0."""
        p = np.asarray(phases, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64)
        return PeriodicCurve(CubicSpline(np.append(p, p[0] + 1.0), np.append(v, v[0]), bc_type="periodic"))

    def __call__(self, phase: ArrayLike) -> FloatArray:
        return np.asarray(self.spline(np.mod(np.asarray(phase, dtype=np.float64), 1.0)), dtype=np.float64)
