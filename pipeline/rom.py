"""Range of motion: running min/max of flexion and repetitions by hysteresis, online.

A repetition is an excursion of the flexion angle up from a valley by more than the hysteresis band h
and back down by more than h; its ROM is peak − valley. h = max(h_min, share × running range), so
the detector adapts from small walking strides to deep squats without a per-exercise setting. Only
samples whose axis has converged count: angles from an unconverged axis are not clinical data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

R_MIN = 0
R_MAX = 1
R_REPS = 2
R_PHASE = 3  # 0 seeking a rise from the valley, 1 rising (peak being tracked)
R_VALLEY = 4
R_PEAK = 5
R_STARTED = 6
N_RSTATE = 7


@dataclass(frozen=True, slots=True)
class RomParams:
    """Repetition detector: h = max(min_hysteresis_deg, hysteresis_share × (max − min))."""

    min_hysteresis_deg: float = 10.0
    hysteresis_share: float = 0.3

    def to_array(self) -> FloatArray:
        return np.array([self.min_hysteresis_deg, self.hysteresis_share])


def new_rom_state() -> FloatArray:
    st = np.zeros(N_RSTATE)
    st[R_MIN] = math.inf
    st[R_MAX] = -math.inf
    return st


@nb.njit(cache=True)
def rom_step(cfg: FloatArray, st: FloatArray, angle_deg: float, valid: bool, countable: bool) -> float:
    """Update with one flexion sample (deg); returns the ROM of a repetition completed now, else NaN.

    ``valid``: the angle is trusted (axis converged) and counts towards min/max. ``countable``: good
    enough to see a repetition (the axis is roughly known; the gyro-driven angle is then right to a
    few percent), so the first repetitions of a short recording are not lost while the cloud tightens.
    """
    if not (valid or countable) or not math.isfinite(angle_deg):
        return math.nan
    a = angle_deg
    if st[R_STARTED] == 0.0:
        st[R_STARTED] = 1.0
        st[R_VALLEY] = a
        st[R_PEAK] = a
    if valid:
        st[R_MIN] = min(st[R_MIN], a)
        st[R_MAX] = max(st[R_MAX], a)
    span = st[R_MAX] - st[R_MIN] if st[R_MAX] >= st[R_MIN] else 0.0
    h = max(cfg[0], cfg[1] * span)
    if st[R_PHASE] == 0.0:
        st[R_VALLEY] = min(st[R_VALLEY], a)
        if a - st[R_VALLEY] > h:
            st[R_PHASE] = 1.0
            st[R_PEAK] = a
    else:
        st[R_PEAK] = max(st[R_PEAK], a)
        if st[R_PEAK] - a > h:
            rom = st[R_PEAK] - st[R_VALLEY]
            st[R_REPS] += 1.0
            st[R_PHASE] = 0.0
            st[R_VALLEY] = a
            return float(rom)
    return math.nan


@nb.njit(cache=True)
def rom_restart(st: FloatArray) -> None:
    """The angle's zero or sign changed (zero pose, branch): extremes so far no longer compare.

    Repetitions already counted stay counted; the detector restarts from the next sample.
    """
    st[R_MIN] = math.inf
    st[R_MAX] = -math.inf
    st[R_PHASE] = 0.0
    st[R_STARTED] = 0.0
