"""Gyroscope readings stuck at the sensor's range limit, and the rates the hinge gives them.

Many MEMS gyroscopes power up at ±250°/s (4.36 rad/s: MPU-6050/9250, ICM-20948, LSM6DS3), and
the shank turns faster than that in ordinary walking (swing peaks of 300-450°/s). A saturated reading
sticks at the limit while the segment turns on: every such sample loses rotation, a few degrees per
stride, which the orientation filter integrates and its accelerometer correction mends only over
seconds. Simulated walking read by ±250°/s gyroscopes (7-15 % of the shank's rows saturated) reads
2.6-38° off after 10 s instead of 0.2-0.4°; with the rebuild below, 0.3-0.5° (BENCHMARKS.md,
session 21). Where the flesh moves the sensor off the hinge (soft tissue), the hinge's rate is off
by the wobble's, amplified where the axis lies near a saturated gyroscope axis: 2-14° there, from
4-36°. Where a sensor axis lies along the knee axis (the usual strap placement) the saturated
component is the flexion rate itself, which the hinge cannot give: nothing is rebuilt (45-54° off),
and only a wider range helps.

:class:`SaturationDetector` finds such readings causally, per gyroscope axis and sign: a reading
equal to the two before it, at the largest magnitude that axis and sign have seen and at least
MIN_LIMIT_RAD_S (the smallest common range is ±125°/s = 2.18 rad/s), sets the limit; from then on
every reading within LIMIT_TOL of it is saturated, until one beyond it shows there was no limit
there. Two equal readings are not enough: at its peak a rate is flat, and two samples either side
of it can read the same count (the real hinge did once, trial 2, at 167°/s of a 2000°/s range);
three at the peak need the rate to stand still within a count for two sample periods. A duplicated
row or a rig turning at a constant rate is harmless: the hinge's rate for it is the reading's. The
detector sees the raw rows, the same online and in batch.

:func:`hinge_rates` rebuilds the saturated components from the hinge: the shank's rate is the
thigh's plus the flexion rate along the axis, g2 = A g1 + θ̇ j2 with A = R2ᵀ Rz(δ)ᵀ R1 (sensor 1 →
sensor 2 at the interval's midpoint). With one or two components of one sensor saturated, the
other equations give θ̇ and the saturated ones by least squares. Each rebuilt component keeps the
sign of its reading and at least its magnitude (the true rate is beyond the limit). Where both
sensors saturate at once (the whole leg swung fast, as the real hinge rig was), the row stays as
read: A then comes from two orientations losing rotation together, and the real hinge read at
±150°/s lost 8.2 → 22.3° (trial 5) to such rows rebuilt just after the axis converged.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.quaternion import conjugate, from_rotvec, multiply, rotz, to_matrix

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: the smallest limit recognised (rad/s): the smallest common range is ±125°/s = 2.18 rad/s, and a
#: slow movement quantised coarsely can repeat a reading below it
MIN_LIMIT_RAD_S = 2.0
#: a reading within this share of the limit is saturated (int16 ranges are 1 count wider on the
#: negative side: 3e-5)
LIMIT_TOL = 1e-3
#: the least singular value of the hinge equations' matrix for a rebuild: with the axis almost along
#: the saturated components the others say too little about the flexion rate
MIN_CONDITION = 0.05

#: no rebuild within this long (s) after a saturated row the hinge could not rebuild (after the axis
#: has converged): that row's lost rotation is in the orientations a rebuild would start from, and
#: the orientation filters take seconds to mend it (VQF's accelerometer time constant is 3 s).
#: Real hinge read at ±150°/s, trial 1: 30.6° without this wait, 20.3° with it (as read: 20.6°)
TRUST_AFTER_S = 3.0


#: rows of the detector's state (8, 3), per axis: the largest magnitude seen (+, −), the limit
#: (+, −; NaN while none is known), the largest limit ever set (+, −; 0: none), the previous reading
#: and the one before it (NaN: none)
_PEAK, _LIMIT, _FOUND, _PREV = 0, 2, 4, 6


@nb.njit(cache=True)
def _scan(g: FloatArray, st: FloatArray, out: NDArray[np.bool_]) -> int:
    """out (N, 3) := saturated readings of g (N, 3) rad/s, updating the state st (8, 3) (rows
    _PEAK ...); returns the number of rows with a saturated reading."""
    rows = 0
    for k in range(g.shape[0]):
        hit = False
        for a in range(3):
            v = g[k, a]
            s = 0 if v >= 0.0 else 1
            m = abs(v)
            sat = False
            lim = st[_LIMIT + s, a]
            if lim == lim:
                if m > lim * (1.0 + LIMIT_TOL):
                    st[_LIMIT + s, a] = math.nan  # a reading beyond it: no limit there
                elif m >= lim * (1.0 - LIMIT_TOL):
                    sat = True
            if (
                st[_LIMIT + s, a] != st[_LIMIT + s, a]
                and v == st[_PREV, a]
                and v == st[_PREV + 1, a]
                and m >= MIN_LIMIT_RAD_S
                and m >= st[_PEAK + s, a]
            ):
                st[_LIMIT + s, a] = m
                st[_FOUND + s, a] = max(st[_FOUND + s, a], m)
                sat = True
            if m > st[_PEAK + s, a]:
                st[_PEAK + s, a] = m
            st[_PREV + 1, a] = st[_PREV, a]
            st[_PREV, a] = v
            out[k, a] = sat
            hit = hit or sat
        if hit:
            rows += 1
    return rows


class SaturationDetector:
    """Saturated readings of one gyroscope, found causally (see the module docstring)."""

    def __init__(self) -> None:
        self._st = np.zeros((8, 3))
        self._st[_LIMIT : _LIMIT + 2] = math.nan
        self._st[_PREV : _PREV + 2] = math.nan
        #: rows seen and rows with a saturated reading
        self.rows = 0
        self.saturated_rows = 0

    def observe(self, g: FloatArray) -> BoolArray:
        """(N, 3) bool: which readings of g (N, 3) rad/s, the next rows, are saturated."""
        if not (g.dtype == np.float64 and g.flags.c_contiguous):
            g = np.ascontiguousarray(g, dtype=np.float64)
        g = g.reshape(-1, 3)
        out = np.zeros(g.shape, dtype=np.bool_)
        self.saturated_rows += _scan(g, self._st, out)
        self.rows += g.shape[0]
        return out

    @property
    def limit_rad_s(self) -> float:
        """The largest limit found so far (rad/s), NaN if none."""
        top = float(self._st[_FOUND : _FOUND + 2].max())
        return top if top > 0.0 else math.nan


def hinge_rates(
    g1: FloatArray, g2: FloatArray, b1: FloatArray, b2: FloatArray, sat1: BoolArray, sat2: BoolArray,
    q1: FloatArray, q2: FloatArray, delta_rad: float, j2: FloatArray, dt: float,
) -> tuple[FloatArray, FloatArray] | None:  # fmt: skip
    """Both gyroscopes' readings (3,) rad/s with the saturated components rebuilt from the hinge.

    Args:
        g1, g2: (3,) rad/s, the readings, sensor frames.
        b1, b2: (3,) rad/s, the filters' bias estimates (the hinge holds for the rates without them).
        sat1, sat2: (3,) bool, the saturated components.
        q1, q2: (4,) wxyz q_earth_sensor of each sensor at the start of the interval.
        delta_rad: the angle stage's heading correction δ (Rz(δ) R2 shares R1's heading).
        j2: (3,) the knee axis in sensor 2's frame, signed so that R1 j1 ≈ Rz(δ) R2 j2.
        dt: the interval the rates cover (s).
    Returns None when the equations cannot give them (components of both sensors saturated, or
    three, or the axis almost along the saturated ones).
    """
    i1, i2 = np.flatnonzero(sat1), np.flatnonzero(sat2)
    if i1.size + i2.size > 2 or (i1.size and i2.size):
        return None
    h1, h2 = g1 - b1, g2 - b2
    # the orientations at the interval's midpoint, turned by the readings (saturated ones too:
    # half a sample's rotation)
    m1 = multiply(q1, from_rotvec(0.5 * dt * h1))
    m2 = multiply(rotz(delta_rad), multiply(q2, from_rotvec(0.5 * dt * h2)))
    a = to_matrix(multiply(conjugate(m2), m1))  # sensor 1 -> sensor 2: (Rz(δ) R2)ᵀ R1
    k1, k2 = h1.copy(), h2.copy()
    k1[i1] = 0.0
    k2[i2] = 0.0
    # unknowns (θ̇, saturated g2 components, saturated g1 components): g2 − A g1 − θ̇ j2 = 0
    cols = [-j2] + [np.eye(3)[i] for i in i2] + [-a[:, i] for i in i1]
    m = np.stack(cols, axis=1)
    if np.linalg.svd(m, compute_uv=False)[-1] < MIN_CONDITION:
        return None
    u = np.linalg.lstsq(m, a @ k1 - k2, rcond=None)[0]
    out1, out2 = g1.copy(), g2.copy()
    for n, i in enumerate(i2):
        out2[i] = _beyond(float(u[1 + n] + b2[i]), float(g2[i]))
    for n, i in enumerate(i1):
        out1[i] = _beyond(float(u[1 + i2.size + n] + b1[i]), float(g1[i]))
    return out1, out2


def _beyond(value: float, reading: float) -> float:
    """``value`` if it has the reading's sign and at least its magnitude, else the reading."""
    return value if value * reading > 0.0 and abs(value) > abs(reading) else reading
