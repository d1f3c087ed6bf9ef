"""The times the filters integrate over, from a recording's timestamps.

Most recordings are stamped by the sensor, at the sample: the stamps are the sample times, regular or
not, and the pipeline integrates the intervals between them as they are. Some are stamped by the host
when a packet arrives (BLE, USB bulk transfers, a buffering serial bridge). Then the samples come in
bursts: several within a millisecond, then a pause as long as the burst. Those intervals say nothing
about when each sample was taken. Integrating them lets one sample's rate stand for the whole burst
and the others for nothing, and costs 2-11° of knee angle in walking and squats
(``benchmarks/quick_robustness.py``, ``burst`` rows).

:func:`is_bursty` recognises such stamps: at least BURST_SHARE of the intervals shorter than
BURST_FRACTION of the mean one. Sampling jitter of ±30 % and dropped samples never do that. For them,
:class:`ArrivalClock` rebuilds the sample times at the sample period T (:func:`nominal_period`),
causally: ``t̂_k = min(s_k, t̂_{k−1} + T (1 + DRIFT))``. No sample can have been taken after it
arrived, and none later than one period after the previous one (Olson, "A passive solution to the
sensor synchronization problem", IROS 2010, with the sample count as the sensor clock). The chain
meets the stamps at the least-delayed sample of each burst, its last. Two corrections keep it there:
- a pause between bursts of twice their usual length or more (the median of the last BURST_HISTORY
  pauses) is a lost packet: the chain moves on by its length at once;
- a burst that ended with fewer samples than usual (the median of the last BURST_HISTORY) lost
  samples inside it: the chain moves on by their periods.
A sample lost before its packet was filled leaves the chain a period behind, and DRIFT catches it up
within a second. (Catching up whenever burst ends arrived late instead followed the link's latency
jitter: walking with 0-15 ms of it read 1.8-3.6°, and 0.7-1.7° without; BENCHMARKS.md.)
A lag beyond MAX_LAG_S that neither explains is a gap, and the chain restarts at the stamp.

:func:`bridge_lost_samples` then fills the intervals that lost samples, stamped either way, with a
rate interpolated between their neighbours' instead of the next sample's held over the whole interval.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: an interval this much shorter than the mean one belongs to a burst ...
BURST_FRACTION = 0.25
#: ... and stamps with at least this share of such intervals are arrival times
BURST_SHARE = 0.25
#: how much faster than T the rebuilt clock may run to catch up with the stamps after a dropped packet
DRIFT = 0.01
#: an interval longer than this share of the period ends a burst
BOUNDARY_FRACTION = 0.5
#: intervals between bursts remembered for a burst's length (a pause of two lengths is a lost packet)
BURST_HISTORY = 16
#: an interval longer than this many periods lost samples (``bridge_lost_samples``): one lost sample
#: makes 2 periods, while sampling jitter of ±30 % of the period makes at most 1.6 (and there each
#: sample's rate is already its whole interval's mean: interpolating made 40 Hz walking 6D worse)
LOST_SAMPLE_FACTOR = 1.75
#: a rebuilt time this far behind its stamp is a gap in the data (s), not a late packet
MAX_LAG_S = 0.1
#: Up to this long, an interval that lost samples (a radio's lost packets) is integrated whole, with
#: its rate interpolated (``bridge_lost_samples``), by the orientation filters and the angle stage's
#: gyro fusion; a longer one is a gap: the orientation filters restart after it. Without a
#: magnetometer a restart loses the heading: walking 6D stamped by a host, 5 % of its 4-sample
#: packets lost, seed 1, read 8.9° restarting from 0.1 s, 3.7° from 0.3 s (rates bridged in both;
#: BENCHMARKS.md session 13).
MAX_GAP_S = 0.3


def is_bursty(dt: Iterable[float]) -> bool:
    """Whether these intervals (s, gaps removed) are host arrival stamps of bursts of samples."""
    d = np.fromiter(dt, dtype=np.float64)
    if d.size < 8:
        return False
    return float(np.mean(d < BURST_FRACTION * d.mean())) >= BURST_SHARE


def nominal_period(dt: Iterable[float]) -> float:
    """The sample period (s) behind these intervals: their median, or for bursts the median over
    bursts of (time from this burst's first stamp to the next one's) / (samples in this burst), which
    dropped samples leave alone where the mean would count them as time."""
    d = np.fromiter(dt, dtype=np.float64)
    if not is_bursty(d):
        return float(np.median(d))
    big = np.flatnonzero(d >= BURST_FRACTION * d.mean())  # the intervals between bursts
    if big.size < 2:
        return float(d.mean())
    elapsed = np.cumsum(d)
    return float(np.median((elapsed[big[1:]] - elapsed[big[:-1]]) / np.diff(big)))


class ArrivalClock:
    """Sample times rebuilt from arrival stamps at a known period (see the module docstring).

    Args:
        period_s: T, the sample period (s), e.g. ``nominal_period`` of the first intervals.
    """

    def __init__(self, period_s: float) -> None:
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"the sample period must be a positive number of seconds, got {period_s!r}")
        self.period_s = period_s
        self._last = math.nan  # t̂ of the previous sample
        self._stamp = math.nan  # ... and its stamp
        # the last BURST_HISTORY bursts: the pause before each (s) and its number of samples; their
        # medians are a burst's length and size
        self._spans = np.full(BURST_HISTORY, math.nan)
        self._sizes = np.full(BURST_HISTORY, math.nan)
        self._spos = 0
        self._size = 0  # samples of the current burst so far

    def times(self, stamps: FloatArray) -> FloatArray:
        """Rebuilt times (N,) s for the next stamps (N,) s, strictly increasing; state carries over."""
        out = np.empty(stamps.shape[0])
        step = self.period_s * (1.0 + DRIFT)
        last, prev = self._last, self._stamp
        for k in range(stamps.shape[0]):
            s = float(stamps[k])
            if last == last and s - prev > BOUNDARY_FRACTION * self.period_s:
                last = self._burst_begins(s - prev, prev, last)
            if last != last or s - last - step > MAX_LAG_S:
                # the first sample, or after a gap the bursts do not explain: the stamp is all there is
                last = s
                self._spans[:] = math.nan
                self._sizes[:] = math.nan
                self._size = 0
            else:
                last = min(s, last + step)  # > last: the stamps increase, last ≤ its own stamp
            self._size += 1
            prev = s
            out[k] = last
        self._last, self._stamp = last, prev
        return out

    def _burst_begins(self, span: float, prev: float, last: float) -> float:
        """A burst begins ``span`` s after the previous stamp ``prev``, whose rebuilt time was
        ``last``; returns the rebuilt time to continue the chain from."""
        spans, sizes = self._spans[np.isfinite(self._spans)], self._sizes[np.isfinite(self._sizes)]
        packets = 0
        if spans.size >= BURST_HISTORY // 2:
            # a burst that ended short of the usual size lost samples inside it: its end was later
            # than rebuilt (but not after it arrived)
            short = max(float(np.median(sizes)) - self._size, 0.0)
            last = min(last + short * self.period_s, prev)
            # a pause of two or more bursts' length: whole packets lost after it
            burst = float(np.median(spans))
            packets = round(span / burst) - 1 if span > 1.5 * burst else 0
            last += packets * burst
        self._spans[self._spos] = span / (packets + 1)
        self._sizes[self._spos] = self._size
        self._spos = (self._spos + 1) % BURST_HISTORY
        self._size = 0
        return last


def lost_samples(dt: FloatArray | float, period_s: float, max_dt_s: float) -> NDArray[np.bool_]:
    """Where an interval dt (s, array or scalar) lost samples: longer than LOST_SAMPLE_FACTOR
    periods, and no gap (at most ``max_dt_s``)."""
    d = np.asarray(dt)
    return (d > LOST_SAMPLE_FACTOR * period_s) & (d <= max_dt_s)


def bridge_lost_samples(
    gyr: FloatArray, dt: FloatArray, prev: FloatArray | None, period_s: float, max_dt_s: float
) -> FloatArray:
    """Gyro rates (N, 3) rad/s for the orientation filters over intervals that lost samples.

    A sample's rate is the mean over the interval it closes, so after lost samples (dt (N,) s longer
    than LOST_SAMPLE_FACTOR periods, up to ``max_dt_s``) it covers only the last period of its
    interval. The filters integrate one rate over the whole interval; holding this sample's would
    stand for the lost ones too. Instead the lost part is interpolated between the previous sample's
    rate (``prev`` (3,) for the first row, None: none) and this one:
    ``g + (g_prev − g)(dt − T)/(2 dt)``. Other rows are returned unchanged.
    """
    out = np.array(gyr, dtype=np.float64)
    lost = lost_samples(dt, period_s, max_dt_s)
    if not lost.any():
        return out
    before = np.empty_like(out)
    before[1:] = gyr[:-1]
    if prev is None:
        lost[0] = False
        before[0] = gyr[0]
    else:
        before[0] = prev
    k = np.flatnonzero(lost)
    share = (dt[k] - period_s) / (2.0 * dt[k])
    out[k] += (before[k] - out[k]) * share[:, None]
    return out
