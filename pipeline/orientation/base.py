"""The contract every orientation filter meets, and the input checks they share.

An orientation filter estimates ``q_earth_sensor`` (wxyz; rotates sensor-frame vectors into the earth
frame, ENU with z up) of one IMU from gyroscope, accelerometer and optional magnetometer samples.
Without magnetometer (6D) the heading is arbitrary (it starts where the first sample puts it and only
drifts with the gyroscope), but it never jumps.

Contract: ``update_batch`` returns exactly what N calls of ``update`` would (bitwise, or to 1e-12).
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class OrientationInputError(ValueError):
    """An input array has the wrong shape or holds values a filter cannot use."""


@runtime_checkable
class OrientationFilter(Protocol):
    """One IMU's orientation estimator (see the module docstring for frames)."""

    @property
    def quat(self) -> FloatArray:
        """(4,) current ``q_earth_sensor`` wxyz (identity before the first sample)."""
        ...

    @property
    def initialized(self) -> bool:
        """True once the filter has been initialised from an accelerometer sample."""
        ...

    @property
    def mag_disturbed(self) -> bool:
        """True when the last step rejected the magnetometer as disturbed."""
        ...

    @property
    def bias(self) -> FloatArray:
        """(3,) rad/s, the current gyroscope bias estimate, sensor frame (zeros if none is estimated)."""
        ...

    @property
    def batch_bias(self) -> FloatArray:
        """(N, 3) rad/s, the bias estimate after each sample of the last ``update_batch`` call."""
        ...

    def reset(self) -> None:
        """Forget all state; the next sample initialises the filter again."""
        ...

    def set_rate(self, rate_hz: float) -> None:
        """The nominal sample rate (Hz) turned out to be rate_hz: use it from the next sample on,
        keeping the orientation and the bias estimate."""
        ...

    def widen_bias(self, bias: FloatArray, limit_deg_s: float) -> None:
        """The gyroscope's offset is beyond the filter's own bias limit (``pipeline.gyro_offset``):
        from the next sample on, estimate the bias within ±limit_deg_s per axis, starting from
        ``bias`` (3,) rad/s, sensor frame. Kept over ``reset``."""
        ...

    def update(self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: float) -> FloatArray:
        """Process one sample and return the new (4,) ``q_earth_sensor``.

        Args:
            gyr: (3,) rad/s, sensor frame.
            acc: (3,) m/s² specific force (+g up at rest), sensor frame.
            mag: (3,) any unit, sensor frame, or None when no new magnetometer sample arrived.
            dt: s since the previous sample (> 0).
        """
        ...

    def update_batch(
        self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: ArrayLike
    ) -> FloatArray:
        """Process N samples and return (N, 4) ``q_earth_sensor`` after each.

        Args:
            gyr: (N, 3) rad/s, sensor frame.
            acc: (N, 3) m/s², sensor frame.
            mag: (N, 3) sensor frame with all-NaN rows meaning "no new magnetometer sample", or None (6D).
            dt: (N,) s, or a scalar for a uniform rate.
        """
        ...


def check_vec3(value: ArrayLike, name: str) -> FloatArray:
    """One finite (3,) vector as float64, or OrientationInputError naming ``name``."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise OrientationInputError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise OrientationInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def check_mag3(mag: ArrayLike) -> FloatArray:
    """A (3,) magnetometer sample: all finite, or all NaN (= no new sample), else OrientationInputError."""
    m = np.asarray(mag, dtype=np.float64)
    if m.shape == (3,) and np.all(np.isnan(m)):
        return m
    return check_vec3(m, "mag")


def check_dt(dt: float) -> float:
    """A positive finite time step in s, or OrientationInputError."""
    value = float(dt)
    if not (value > 0.0 and math.isfinite(value)):
        raise OrientationInputError(f"dt must be a positive finite number of seconds, got {dt!r}")
    return value


def check_batch(
    gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray]:
    """Validate batch inputs; returns C-contiguous float64 (N,3), (N,3), (N,3) | None, (N,).

    A magnetometer row must be all finite (a new sample) or all NaN (no new sample).
    """
    g = np.ascontiguousarray(gyr, dtype=np.float64)
    a = np.ascontiguousarray(acc, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3:
        raise OrientationInputError(f"gyr must have shape (N, 3), got {g.shape}")
    n = g.shape[0]
    if a.shape != (n, 3):
        raise OrientationInputError(f"acc must have shape ({n}, 3) like gyr, got {a.shape}")
    for name, arr in (("gyr", g), ("acc", a)):
        bad = ~np.all(np.isfinite(arr), axis=1)
        if np.any(bad):
            row = int(np.argmax(bad))
            raise OrientationInputError(f"{name} row {row} is not finite: {arr[row].tolist()}")
    m: FloatArray | None = None
    if mag is not None:
        m = np.ascontiguousarray(mag, dtype=np.float64)
        if m.shape != (n, 3):
            raise OrientationInputError(f"mag must have shape ({n}, 3) like gyr, got {m.shape}")
        fin = np.isfinite(m)
        partial = np.any(fin, axis=1) & ~np.all(fin, axis=1)
        partial |= np.any(np.isinf(m), axis=1)
        if np.any(partial):
            row = int(np.argmax(partial))
            raise OrientationInputError(
                f"mag row {row} must be all finite or all NaN (no new sample), got {m[row].tolist()}"
            )
    d = np.asarray(dt, dtype=np.float64)
    if d.ndim == 0:
        d = np.full(n, float(d))
    d = np.ascontiguousarray(d)
    if d.shape != (n,):
        raise OrientationInputError(f"dt must be a scalar or have shape ({n},), got {d.shape}")
    bad_dt = ~((d > 0.0) & np.isfinite(d))
    if np.any(bad_dt):
        row = int(np.argmax(bad_dt))
        raise OrientationInputError(
            f"dt row {row} must be a positive finite number of seconds, got {d[row]!r}"
        )
    return g, a, m, d
