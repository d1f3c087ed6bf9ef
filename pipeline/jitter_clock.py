"""Stamps that scatter about a regular sample clock: the test that tells them from irregular
sampling, and the clock rebuilt from them.

A MEMS IMU samples on its own clock (its output data rate). A host or a microcontroller that stamps
each sample when it reads it adds its own, varying latency: the stamps scatter about the regular
sample times. Integrated as they are, each interval is wrong by the difference of two stamps' errors,
and every orientation with it by about the rate times a stamp's error: simulated walking at 40 Hz,
stamped within ±15 % of the period, read 0.84-1.07° instead of 0.23-0.43° (BENCHMARKS.md, session
20). Other recordings really are sampled irregularly (a loop that polls a sensor when it gets to it,
a file resampled at uneven times): their stamps are right, and a regular clock would be wrong
(walking at 40 Hz sampled within ±30 %: 0.33-0.49° as stamped, 1.6-3.7° on a regular clock).

The stamps alone cannot tell the two apart; the gyroscopes can. A sample is the mean rate over the
interval it closes, so it lies on the rate's curve at about that interval's midpoint. Each sample is
predicted linearly from its two neighbours at the midpoints of either time base: r (N, 3) is its
residual against the prediction on the regular clock, D the stamps' prediction minus the clock's.
Where the stamps are the sample times, r = D + e; where the clock is, r = e (e: curvature and noise,
which do not depend on the stamps' scatter). So the regression coefficient
β = Σ r·D / Σ D·D is about 1 for irregular sampling and about 0 for scattered stamps; simulated
walking, squats and knee extensions give 0.75-1.02 and −0.75-0.39 (BENCHMARKS.md, session 20).

:class:`JitterClock` is the regular clock (a first-order phase-locked loop on the stamps, causal, so
online and batch rebuild the same times).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: share of each stamp's deviation from the clock's prediction the clock's phase follows: it
#: averages the scatter over about 1/LOCK_GAIN samples (its own error is about 0.1 of the scatter's)
LOCK_GAIN = 0.02
#: ... and its period (per period of deviation): LOCK_GAIN² / 4, critically damped. A period off by
#: 0.4 % (the median interval of 12 s of stamps scattered within ±30 %) would otherwise keep the clock
#: a fifth of a period behind its stamps, and every interval 0.4 % long
PERIOD_GAIN = LOCK_GAIN**2 / 4.0
#: a stamp this far (s) beyond the clock's next tick ends the lock: a gap, the clock restarts there
MAX_SLIP_S = 0.3
#: the stamps must scatter about the clock by at least this share of the period (rms) for the test
#: to say anything: closer stamps cost nothing, whichever they are
MIN_SCATTER = 0.03
#: the stamps scatter about a clock where β is below this by at least BETA_MARGIN standard errors
#: (else they are taken as they are, as without the test: simulated knee extensions sampled within
#: ±30 % at 125 Hz for 12 s gave β = 0.44 ± 0.12 once)
BETA_CLOCK = 0.5
BETA_MARGIN = 2.0
#: intervals longer than this many periods lost samples: the midpoint model does not hold there
MAX_INTERVAL = 1.75


class JitterClock:
    """Sample times rebuilt on a regular clock from stamps that scatter about it.

    A second-order phase-locked loop. Each stamp s_k moves the clock by whole periods
    n = max(1, round((s_k − t̂_{k−1}) / T)) (n > 1 where samples were lost) to p = t̂_{k−1} + n T, then
    LOCK_GAIN of the way to the stamp, t̂_k = p + LOCK_GAIN (s_k − p), and the period by
    PERIOD_GAIN (s_k − p) / n. The clock restarts at a stamp more than MAX_SLIP_S beyond p (a gap
    in the data), keeping its period.

    Args:
        period_s: T, the sample period (s) to start from, e.g. the median of the stamps' intervals.
    """

    def __init__(self, period_s: float) -> None:
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"the sample period must be a positive number of seconds, got {period_s!r}")
        self.period_s = period_s  # the loop's current period (s)
        self._last = math.nan  # t̂ of the previous sample

    def times(self, stamps: FloatArray) -> FloatArray:
        """Rebuilt times (N,) s for the next stamps (N,) s, strictly increasing; state carries over."""
        out = np.empty(stamps.shape[0])
        period, last = self.period_s, self._last
        for k in range(stamps.shape[0]):
            s = float(stamps[k])
            if last != last:
                last = s
            else:
                n = max(1, round((s - last) / period))
                p = last + n * period
                err = s - p  # within ±T/2 unless a gap: t̂ moves on by at least T (1 − LOCK_GAIN/2)
                if err > MAX_SLIP_S:
                    last = s
                else:
                    last = p + LOCK_GAIN * err
                    period += PERIOD_GAIN * err / n
            out[k] = last
        self.period_s, self._last = period, last
        return out


def _midpoint_prediction(t: FloatArray, g: FloatArray) -> FloatArray:
    """Each interior sample of g (N, 3) predicted linearly from its neighbours at the midpoints of
    the intervals they close, times t (N,) s: (N − 2, 3)."""
    m = np.empty(t.shape[0])
    m[1:] = 0.5 * (t[1:] + t[:-1])
    m[0] = t[0] - 0.5 * (t[1] - t[0])
    w = (m[1:-1] - m[:-2]) / (m[2:] - m[:-2])
    return g[:-2] + (g[2:] - g[:-2]) * w[:, None]


def stamp_regression(
    t: FloatArray, gyrs: tuple[FloatArray, ...], period_s: float
) -> tuple[float, float, float]:
    """β, its standard error and the stamps' rms scatter about the clock (share of the period) for
    stamps t (N,) s of the gyroscope rates in ``gyrs`` ((N, 3) rad/s each), period T (s); see the
    module docstring. β and its error are NaN where no row can tell (regular stamps)."""
    n = t.shape[0]
    if n < 4:
        return math.nan, math.nan, 0.0
    clock = JitterClock(period_s).times(t)
    scatter = float(np.sqrt(np.mean((t - clock) ** 2))) / period_s
    dt = np.diff(t)
    ok = (dt > 0.0) & (dt <= MAX_INTERVAL * period_s)
    rows = ok[:-1] & ok[1:]  # both intervals of an interior sample's neighbours ...
    rows[1:] &= ok[:-2]  # ... and the one before (the first sample's midpoint is extrapolated)
    num = den = rr = 0.0
    count = 0
    for g in gyrs:
        on_clock = _midpoint_prediction(clock, g)
        r = (g[1:-1] - on_clock)[rows]
        d = (_midpoint_prediction(t, g) - on_clock)[rows]
        num += float(np.sum(r * d))
        den += float(np.sum(d * d))
        rr += float(np.sum(r * r))
        count += r.size
    if not den > 0.0 or count < 2:
        return math.nan, math.nan, scatter
    beta = num / den
    se = math.sqrt(max(rr - beta * num, 0.0) / (count - 1) / den)
    return beta, se, scatter


def stamps_scatter_about_a_clock(t: FloatArray, gyrs: tuple[FloatArray, ...], period_s: float) -> bool:
    """Whether stamps t (N,) s are a regular sample clock read with jitter (rather than the times
    of irregular samples), judged by the gyroscopes ``gyrs``; False where they cannot tell."""
    dt = np.diff(t)
    if dt.size == 0 or float(np.max(np.abs(dt - period_s))) < MIN_SCATTER * period_s:
        return False  # regular stamps (the common case, and the test's loop costs 1 µs a row)
    beta, se, scatter = stamp_regression(t, gyrs, period_s)
    return scatter >= MIN_SCATTER and bool(beta + BETA_MARGIN * se < BETA_CLOCK)
