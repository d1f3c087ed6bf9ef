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
walking, squats and knee extensions give 0.85-1.07 and −0.36-0.12 (±15 %; ±5 % at 100 Hz, too
little to cost anything, −1.06-0.37 with standard errors up to 0.67; BENCHMARKS.md, session 20).

:class:`JitterClock` is the regular clock (a second-order phase-locked loop on the stamps, causal, so
online and batch rebuild the same times); :func:`stamps_scatter_about_a_clock` judges a whole
recording, :class:`ClockTest` a live stream as its rows come.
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
#: ±30 % at 125 Hz for 12 s gave β = 0.44 ± 0.12 once, before slowly changing rates were left out)
BETA_CLOCK = 0.5
BETA_MARGIN = 2.0
#: intervals longer than this many periods lost samples: the midpoint model does not hold there
MAX_INTERVAL = 1.75
#: a rate component counts where its neighbours differ by at least this (rad/s; gyroscope noise is
#: 0.002-0.01 rad/s per sample)
MIN_RATE_CHANGE = 0.05
#: rate components that must count before any verdict (on a few dozen, the standard error is no
#: guide: walking's first 0.5 s of motion gave β = 2.9 ± 1.6 on 18 of them)
MIN_TEST_VALUES = 500
#: online (``ClockTest``): how long the test goes on without a verdict (s), and the rows it judges at once
MAX_TEST_S = 120.0
GROUP_ROWS = 32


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


def _row_terms(
    t: FloatArray, clock: FloatArray, gyrs: tuple[FloatArray, ...], period_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Each interior row's share of the regression (rows 1 … N − 2 of stamps t (N,) s, their clock
    times (N,) s and the gyroscopes' rates (N, 3) rad/s): Σ r·D, Σ D·D, Σ r·r and the number of
    values, (N − 2,) each; rows next to an interval that lost samples count nothing."""
    dt = np.diff(t)
    ok = (dt > 0.0) & (dt <= MAX_INTERVAL * period_s)
    rows = ok[:-1] & ok[1:]  # both intervals of an interior sample's neighbours ...
    rows[1:] &= ok[:-2]  # ... and the one before (the first sample's midpoint is extrapolated)
    r = np.concatenate([g[1:-1] - _midpoint_prediction(clock, g) for g in gyrs], axis=1)
    d = np.concatenate([_midpoint_prediction(t, g) - _midpoint_prediction(clock, g) for g in gyrs], axis=1)
    # only rates that change well beyond the noise: D is computed from the noisy neighbours, and
    # where they only differ by noise it pulls β towards 0 (a still start read as scattered stamps)
    change = np.concatenate([np.abs(g[2:] - g[:-2]) for g in gyrs], axis=1)
    use = rows[:, None] & (change >= MIN_RATE_CHANGE)
    r[~use] = 0.0
    d[~use] = 0.0
    return (
        np.sum(r * d, axis=1),
        np.sum(d * d, axis=1),
        np.sum(r * r, axis=1),
        np.sum(use, axis=1).astype(np.float64),
    )


def _verdict(
    num: FloatArray, den: FloatArray, rr: FloatArray, count: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """β and its standard error from (running) sums of the row terms; NaN where nothing tells."""
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(den > 0.0, num / den, math.nan)
        se = np.sqrt(np.maximum(rr - beta * num, 0.0) / np.maximum(count - 1.0, 1.0) / den)
    return beta, np.where((den > 0.0) & (count >= 2.0), se, math.nan)


def stamp_regression(
    t: FloatArray, gyrs: tuple[FloatArray, ...], period_s: float
) -> tuple[float, float, float]:
    """β, its standard error and the stamps' rms scatter about the clock (share of the period) for
    stamps t (N,) s of the gyroscope rates in ``gyrs`` ((N, 3) rad/s each), period T (s); see the
    module docstring. β and its error are NaN where no row can tell (regular stamps)."""
    if t.shape[0] < 4:
        return math.nan, math.nan, 0.0
    clock = JitterClock(period_s).times(t)
    scatter = float(np.sqrt(np.mean((t - clock) ** 2))) / period_s
    sums = [np.array([x.sum()]) for x in _row_terms(t, clock, gyrs, period_s)]
    beta, se = _verdict(*sums)
    if sums[3][0] < MIN_TEST_VALUES:
        return math.nan, math.nan, scatter
    return float(beta[0]), float(se[0]), scatter


def _says_clock(beta: FloatArray, se: FloatArray, scatter: FloatArray) -> NDArray[np.bool_]:
    """The rule (elementwise): the stamps scatter enough, and β lies below BETA_CLOCK by BETA_MARGIN
    standard errors (NaN, where nothing tells: False)."""
    with np.errstate(invalid="ignore"):
        return (scatter >= MIN_SCATTER) & (beta + BETA_MARGIN * se < BETA_CLOCK)


def stamps_scatter_about_a_clock(t: FloatArray, gyrs: tuple[FloatArray, ...], period_s: float) -> bool:
    """Whether stamps t (N,) s are a regular sample clock read with jitter (rather than the times
    of irregular samples), judged by the gyroscopes ``gyrs``; False where they cannot tell."""
    dt = np.diff(t)
    if dt.size == 0 or float(np.max(np.abs(dt - period_s))) < MIN_SCATTER * period_s:
        return False  # regular stamps (the common case, and the test's loop costs 1 µs a row)
    beta, se, scatter = stamp_regression(t, gyrs, period_s)
    return bool(_says_clock(np.array(beta), np.array(se), np.array(scatter)))


class ClockTest:
    """The test of ``stamps_scatter_about_a_clock``, online: fed rows as they come (one or many at a
    time, the same verdict on the same row either way), it says at which row the evidence became
    decisive. Its own JitterClock runs along, so a pipeline that takes the verdict continues on it.

    The rows are judged in groups of GROUP_ROWS (a verdict falls on a group's last row): one row at
    a time, the vectorised regression cost about 175 µs a row, a group of them about as much as one.
    A row's evidence is complete when the next row arrives (a sample is predicted from both its
    neighbours). From MIN_TEST_VALUES rate components on, the test decides "jittered" where the
    running regression meets the whole-file rule, and gives up (the stamps are the sample times, or
    cannot tell) where β exceeds BETA_CLOCK by BETA_MARGIN standard errors, or after MAX_TEST_S of
    rows whatever the evidence (a still stream never gives any).

    Args:
        period_s: the sample period (s).
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.clock = JitterClock(period_s)
        self.decided = False  # a verdict either way: the test has stopped
        self._hist_t = np.empty(0)  # the last (up to) 3 judged rows: stamps, clock times, rates
        self._hist_c = np.empty(0)
        self._hist_g: tuple[FloatArray, FloatArray] = (np.empty((0, 3)), np.empty((0, 3)))
        self._pending: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []  # rows not judged yet
        self._n_pending = 0
        self._sums = np.zeros(5)  # Σ r·D, Σ D·D, Σ r·r, values, Σ (t − t̂)²
        self._rows = 0  # rows judged

    def observe(self, t: FloatArray, gyr1: FloatArray, gyr2: FloatArray) -> tuple[FloatArray, int | None]:
        """Stamps t (N,) s and raw rates (N, 3) rad/s of the next rows; returns their clock times
        (N,) s and the index of the row at which the stamps were found to scatter about the clock
        (None: not in these rows)."""
        clock = self.clock.times(t)
        if self.decided:
            return clock, None
        self._pending.append((t, clock, gyr1, gyr2))
        self._n_pending += t.shape[0]
        ready = (self._n_pending // GROUP_ROWS) * GROUP_ROWS  # whole groups to judge now
        if ready == 0:
            return clock, None
        pend = [np.concatenate([p[i] for p in self._pending]) for i in range(4)]
        rest = self._n_pending - ready
        self._pending = [(pend[0][ready:], pend[1][ready:], pend[2][ready:], pend[3][ready:])] if rest else []
        self._n_pending = rest
        hit = self._judge(pend[0][:ready], pend[1][:ready], pend[2][:ready], pend[3][:ready])
        if hit is None:
            return clock, None
        # the hit row's index among this call's rows (the pending rows before them came first)
        return clock, hit - (ready + rest - t.shape[0])

    def _judge(self, t: FloatArray, clock: FloatArray, gyr1: FloatArray, gyr2: FloatArray) -> int | None:
        """Add whole groups of rows to the regression; the index of the row (a group's last) where
        it found a clock, else None (``decided`` says whether it gave up)."""
        h = self._hist_t.shape[0]
        tt = np.concatenate([self._hist_t, t])
        cc = np.concatenate([self._hist_c, clock])
        gs = (np.concatenate([self._hist_g[0], gyr1]), np.concatenate([self._hist_g[1], gyr2]))
        n = t.shape[0]
        # the rows' running sums, row by row, in order
        inc = np.zeros((n, 5))
        inc[:, 4] = (t - clock) ** 2
        if tt.shape[0] >= 3:
            terms = np.stack(_row_terms(tt, cc, gs, self.period_s), axis=1)  # interior rows 1 … L − 2
            # interior row j is complete with row j + 1, which is row j + 1 − h here
            first = max(h - 1, 1)
            for j in range(first, tt.shape[0] - 1):
                inc[j + 1 - h, :4] = terms[j - 1]
        run = np.cumsum(np.concatenate([self._sums[None], inc]), axis=0)[GROUP_ROWS::GROUP_ROWS]
        ends = np.arange(GROUP_ROWS - 1, n, GROUP_ROWS)  # the groups' last rows
        rows = self._rows + ends + 1
        beta, se = _verdict(run[:, 0], run[:, 1], run[:, 2], run[:, 3])
        scatter = np.sqrt(run[:, 4] / rows) / self.period_s
        enough = run[:, 3] >= MIN_TEST_VALUES
        hit = enough & _says_clock(beta, se, scatter)
        stop = (enough & (beta - BETA_MARGIN * se > BETA_CLOCK)) | (rows * self.period_s >= MAX_TEST_S)
        self._sums = run[-1].copy()
        self._rows += n
        self._hist_t, self._hist_c = tt[-3:], cc[-3:]
        self._hist_g = (gs[0][-3:], gs[1][-3:])
        k_hit = int(np.argmax(hit)) if hit.any() else n
        k_stop = int(np.argmax(stop)) if stop.any() else n
        if k_hit < n and k_hit <= k_stop:
            self.decided = True
            return int(ends[k_hit])
        if k_stop < n:
            self.decided = True
        return None
