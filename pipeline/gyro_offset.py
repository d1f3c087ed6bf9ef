"""Gyroscope offsets beyond what the orientation filters estimate, measured in the first still second.

VQF (and AQUA as configured here) estimate a gyroscope bias within ±2°/s per axis: VQF clips its
estimate to ``biasClip`` = 2°/s and detects rest only while the low-passed rate stays within it.
Consumer MEMS gyroscopes leave the factory with zero-rate offsets of several °/s (the MPU-9250's
datasheet allows ±5°/s); uncalibrated, such an offset is never estimated. The orientation drifts
at the offset's rate, and the knee axis and angle stages see it in every rate: simulated seated
extensions with offsets of std 2.9°/s per axis read 67° (9D) and 100° (6D) off at t ≥ 10 s
(BENCHMARKS.md, session 15).

Both sensors still for a second (the angle stage's stillness, ``pipeline.zero_pose.still_step``:
every rate below ``still_gyro_rad_s``, specific force within ``still_acc_m_s2`` of its norm at
rest) give each gyroscope's offset as its mean rate. A
sensor whose mean exceeds ``LIMIT_FROM_DEG_S`` on an axis, and whose accelerometer confirms that it
did not turn (``StillSecondOffsets``), gets a filter that estimates its bias within
±WIDE_LIMIT_DEG_S, started from that mean (``OrientationFilter.widen_bias``); offsets within the
filters' own reach change nothing. The first still second that was no movement decides, once.

The detector sees the same raw rows online and in batch, and names the row where it decided, so the
pipeline can widen the filters after exactly that row in both.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from pipeline.angle_state import GRAVITY_M_S2
from pipeline.zero_pose import still_rows, still_step

FloatArray = NDArray[np.float64]

#: a mean rate beyond this (deg/s, any axis) in the first still second is an offset the filters'
#: own ±2°/s estimate cannot follow reliably (VQF's rest test compares the low-passed rate, sway
#: and noise included, with 2°/s)
LIMIT_FROM_DEG_S = 1.5
#: the bias limit given to a sensor with such an offset (deg/s per axis)
WIDE_LIMIT_DEG_S = 8.0
#: rows averaged at each end of the window for the accelerometer test (sensor noise and sway)
N_EDGE = 16


class StillSecondOffsets:
    """Watches raw rows until both sensors have been still for ``window_s``; then holds each sensor's
    mean rate over that window.

    A slow, steady movement can pass for stillness (every rate below ``gyro_lim``); its mean rate
    is then no offset. The accelerometers tell: over the window, an offset leaves the specific force
    where it was, while a rotation by the mean rate turns it by Δa = −(b T) × a₀ (sensor frame). A
    sensor's mean beyond LIMIT_FROM_DEG_S counts as its offset only where the specific force moved
    less than half as far from its start as from that prediction; otherwise the window was a
    movement and the search goes on (simulated squats without a still start: their first "still"
    second turned the specific force by 0.7-2.6° while the gyroscopes said 2°).

    Args:
        window_s: still time needed (s).
        gyro_lim: largest rate norm (rad/s) of a still sensor. acc_lim: largest | ‖a‖ − its norm at
            rest | (m/s², see ``pipeline.zero_pose.still_step``).
    """

    def __init__(self, window_s: float, gyro_lim: float, acc_lim: float) -> None:
        self.window_s = window_s
        self.gyro_lim = gyro_lim
        self.acc_lim = acc_lim
        self.decided = False
        #: (2, 3) rad/s, each sensor's mean rate over the still second once decided
        self.mean: FloatArray | None = None
        self._beyond: list[int] = []  # see beyond()
        self._t0 = math.nan  # start of the current still run (NaN: none)
        self._head = np.zeros((2, 3))  # sum of the specific forces of its first N_EDGE rows ...
        self._n_head = 0
        self._tail: deque[tuple[FloatArray, FloatArray]] = deque(maxlen=N_EDGE)  # ... and its last rows
        self._sum = np.zeros((2, 3))
        self._n = 0
        # the stillness test's state (``pipeline.zero_pose.still_step``): each sensor's ‖acc‖ at rest
        # and the time of the last row seen
        self._rest = np.full(2, GRAVITY_M_S2)
        self._t_prev = math.nan

    def break_run(self) -> None:
        """A movement, or a gap in the data: the still run ends."""
        self._t0 = math.nan
        self._sum[:] = 0.0
        self._n = 0
        self._n_head = 0
        self._tail.clear()

    def observe(
        self, t: FloatArray, g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray
    ) -> int | None:
        """Rows t (N,) s, rates g_n (N, 3) rad/s and specific forces a_n (N, 3) m/s², sensor frames.

        Returns the row (0..N-1) on which it decided, else None (also once decided). The sums run
        row by row in either form (one block, or one row per call): the same means, the same row.
        """
        if self.decided or t.shape[0] == 0:
            return None
        if t.shape[0] == 1:
            return 0 if self._observe_one(float(t[0]), g1[0], g2[0], a1[0], a2[0]) else None
        still = self._still(t, g1, g2, a1, a2)
        pos = 0
        while pos < t.shape[0]:
            k = self._scan(t[pos:], g1[pos:], g2[pos:], a1[pos:], a2[pos:], still[pos:])
            if k is None:
                return None
            if self._settle(float(t[pos + k])):
                return pos + k
            pos += k + 1
        return None

    def _scan(
        self, t: FloatArray, g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray,
        still: NDArray[np.bool_],
    ) -> int | None:  # fmt: skip
        """Add rows to the run until one completes the window (its index), else None."""
        n = t.shape[0]
        idx = np.arange(n)
        last_moving = np.maximum.accumulate(np.where(still, -1, idx))
        start = last_moving + 1  # first row of each row's still run, within these rows
        carried = last_moving < 0  # the run began before these rows (or at their first)
        t0 = np.where(carried & (self._t0 == self._t0), self._t0, t[np.minimum(start, n - 1)])
        done = np.flatnonzero(still & (t - t0 >= self.window_s))
        end = int(done[0]) if done.size else n - 1
        if not still[end]:
            self.break_run()
            return None
        s = int(start[end])
        if s > 0 or self._t0 != self._t0:
            self._begin(float(t[s]))
        for i in range(s, min(end + 1, s + N_EDGE - self._n_head)):
            self._add_head(a1[i], a2[i])
        for i in range(max(s, end + 1 - N_EDGE), end + 1):
            self._tail.append((a1[i], a2[i]))
        for k, g in enumerate((g1, g2)):
            # sequential sums from the carried one, exactly as row-by-row calls add them
            self._sum[k] = np.cumsum(np.vstack([self._sum[k : k + 1], g[s : end + 1]]), axis=0)[-1]
        self._n += end + 1 - s
        return end if done.size else None

    def _observe_one(self, t: float, g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray) -> bool:
        dt = t - self._t_prev if self._t_prev == self._t_prev else 0.0
        self._t_prev = t
        still = still_step(self.gyro_lim, self.acc_lim, self._rest, dt, g1, g2, a1, a2)
        if not still:
            self.break_run()
            return False
        if self._t0 != self._t0:
            self._begin(t)
        if self._n_head < N_EDGE:
            self._add_head(a1, a2)
        self._tail.append((a1, a2))
        self._sum[0] += g1
        self._sum[1] += g2
        self._n += 1
        return t - self._t0 >= self.window_s and self._settle(t)

    def _still(
        self, t: FloatArray, g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray
    ) -> NDArray[np.bool_]:
        # the angle stage's test (pipeline.zero_pose.still_step), row by row in either form, from
        # this detector's own state: both forms decide on the same row
        still = still_rows(self.gyro_lim, self.acc_lim, self._rest, self._t_prev, t, g1, g2, a1, a2)
        self._t_prev = float(t[-1])
        return still

    def _begin(self, t: float) -> None:
        self._t0 = t
        self._head[:] = 0.0
        self._n_head = 0
        self._tail.clear()
        self._sum[:] = 0.0
        self._n = 0

    def _add_head(self, a1: FloatArray, a2: FloatArray) -> None:
        self._head[0] += a1
        self._head[1] += a2
        self._n_head += 1

    def _settle(self, t: float) -> bool:
        """The window is complete at time t: decide, or (a movement) end the run and go on.
        Returns whether it decided."""
        mean = self._sum / self._n
        span = t - self._t0
        lim = math.radians(LIMIT_FROM_DEG_S)
        tail = np.zeros((2, 3))
        for a1, a2 in self._tail:
            tail[0] += a1
            tail[1] += a2
        tail /= len(self._tail)
        widen = []
        for k in range(2):
            if float(np.abs(mean[k]).max()) <= lim:
                continue
            # the specific force at both ends of the window, each averaged over N_EDGE rows
            a0 = self._head[k] / self._n_head
            moved = tail[k] - a0
            predicted = -np.cross(mean[k] * span, a0)  # a rotation by the mean rate
            if float(np.linalg.norm(predicted)) < lim * span * GRAVITY_M_S2:
                continue  # about the vertical: the accelerometer cannot tell; left to the filter
            if float(np.linalg.norm(moved)) >= 0.5 * float(np.linalg.norm(moved - predicted)):
                self.break_run()  # the sensor turned: a slow movement, not an offset
                return False
            widen.append(k)
        self.mean = mean
        self._beyond = widen
        self.decided = True
        return True

    def beyond(self) -> list[int]:
        """Sensors (0, 1) whose first-still-second mean is an offset beyond the filters' reach (empty
        until decided)."""
        return self._beyond

    def status(self) -> str:
        """One line for the summary ("" when no offset was beyond the filters' own reach)."""
        sensors = self.beyond()
        if not sensors or self.mean is None:
            return ""
        parts = [
            f"sensor {k + 1} ({', '.join(f'{math.degrees(v):+.1f}' for v in self.mean[k])}) deg/s"
            for k in sensors
        ]
        return (
            f"{'; '.join(parts)} at the first still second: beyond the filters' 2 deg/s bias limit, "
            f"estimated within {WIDE_LIMIT_DEG_S:g} deg/s from there"
        )
