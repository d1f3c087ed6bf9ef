"""Adapter around the ``vqf`` package behind the ``OrientationFilter`` protocol.

VQF: D. Laidig, T. Seel, "VQF: Highly Accurate IMU Orientation Estimation with Bias Estimation and
Magnetic Disturbance Rejection", Information Fusion 91:187-204, 2023, doi:10.1016/j.inffus.2022.10.014.
The C++ implementation (``vqf.VQF``) is used; its earth frame is ENU (z up, the 9D heading puts the
horizontal magnetic field along +y), its quaternion is sensor → earth wxyz, i.e. ``q_earth_sensor``.

Adapter decisions (checked against the installed vqf 2.1.2 sources):
- VQF needs a fixed sample time Ts, so it is built with ``1 / rate_hz``. Its strapdown step integrates
  gyr·Ts; each sample's gyroscope rate is therefore passed scaled by ``dt / Ts``, so the rotation
  integrated over an irregular step (jittered timestamps, a dropped sample) is the rate times the
  actual ``dt``, as in AQUA. Only VQF's own low-pass time constants still count in nominal samples.
- VQF ignores an all-zero magnetometer vector (``VQF::updateMag`` returns early for [0 0 0]). A missing
  sample (``None`` online, an all-NaN row in a batch) is therefore passed as zeros, which makes
  ``updateBatch`` with zero rows identical to per-sample ``update`` without magnetometer.
- For a magnetometer at a lower rate than the gyroscope, set ``VqfParams.mag_rate_hz`` so that VQF's
  magnetometer coefficients (``magTs``) and timers use the true interval.
- ``quat`` is always VQF's 9D quaternion; without magnetometer samples its heading offset ``delta`` stays 0
  and it equals the 6D quaternion exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import vqf
from numpy.typing import ArrayLike

from pipeline.orientation.base import FloatArray, check_batch, check_dt, check_mag3, check_vec3

#: uncertainty (deg/s) given to VQF with a start-rest bias estimate (``widen_bias``): a mean over a
#: second of standing holds the sway of the leg too
WIDE_BIAS_SIGMA_DEG_S = 1.0


class VqfParamsError(ValueError):
    """A VqfParams field is out of range."""


def _is_vec3(x: object) -> bool:
    return type(x) is np.ndarray and x.shape == (3,) and x.dtype == np.float64


@dataclass(frozen=True, slots=True)
class VqfParams:
    """The VQF settings KneeTrack exposes (names mirror vqf's camelCase ones; defaults are vqf's).

    Attributes:
        tau_acc: s, accelerometer low-pass time constant (``tauAcc``).
        tau_mag: s, magnetometer correction time constant (``tauMag``).
        motion_bias_est: estimate the gyroscope bias during motion (``motionBiasEstEnabled``).
        rest_bias_est: estimate the gyroscope bias at rest (``restBiasEstEnabled``).
        mag_dist_rejection: magnetic disturbance rejection (``magDistRejectionEnabled``).
        mag_rate_hz: magnetometer rate if lower than the gyroscope rate; None = same rate.
    """

    tau_acc: float = 3.0
    tau_mag: float = 9.0
    motion_bias_est: bool = True
    rest_bias_est: bool = True
    mag_dist_rejection: bool = True
    mag_rate_hz: float | None = None

    def __post_init__(self) -> None:
        for name in ("tau_acc", "tau_mag"):
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise VqfParamsError(f"VqfParams.{name} must be >= 0 and finite, got {v!r}")
        if self.mag_rate_hz is not None and not (self.mag_rate_hz > 0.0 and math.isfinite(self.mag_rate_hz)):
            raise VqfParamsError(
                f"VqfParams.mag_rate_hz must be positive and finite or None, got {self.mag_rate_hz!r}"
            )


class VqfFilter:
    """VQF for one IMU; implements ``OrientationFilter`` (see the module docstring for the adapter rules).

    Args:
        params: settings, defaults to ``VqfParams()``.
        rate_hz: nominal gyroscope/accelerometer sample rate, Hz.
    """

    def __init__(self, params: VqfParams | None = None, *, rate_hz: float) -> None:
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise VqfParamsError(f"rate_hz must be positive and finite, got {rate_hz!r}")
        self.params = params if params is not None else VqfParams()
        self.rate_hz = float(rate_hz)
        self._extra: dict[str, float] = {}  # VQF parameters beyond ``params`` (a widened bias clip)
        self._vqf: Any = self._make_vqf(self._extra)
        self._buf = np.zeros((3, 3))  # rows: gyr, acc, mag of the online sample
        self._batch_bias = np.zeros((0, 3))
        self._initialized = False

    def _make_vqf(self, extra: dict[str, float]) -> Any:
        p = self.params
        mag_ts = -1.0 if p.mag_rate_hz is None else 1.0 / p.mag_rate_hz
        return vqf.VQF(
            1.0 / self.rate_hz,
            -1.0,
            mag_ts,
            tauAcc=p.tau_acc,
            tauMag=p.tau_mag,
            motionBiasEstEnabled=p.motion_bias_est,
            restBiasEstEnabled=p.rest_bias_est,
            magDistRejectionEnabled=p.mag_dist_rejection,
            **extra,
        )

    def reset(self) -> None:
        """Forget all state (VQF ``resetState``)."""
        self._vqf.resetState()
        self._initialized = False

    def widen_bias(self, bias: FloatArray, limit_deg_s: float) -> None:
        """VQF clips its bias estimate to ``biasClip`` (2°/s) and only detects rest while the
        low-passed rate is within it: a VQF with ``biasClip = limit_deg_s`` takes over this one's
        state, with the bias estimate ``bias`` (rad/s) and an uncertainty of WIDE_BIAS_SIGMA_DEG_S."""
        self._extra = {**self._extra, "biasClip": float(limit_deg_s)}
        self._rebuild()
        self._vqf.setBiasEstimate(np.array(bias, dtype=np.float64), math.radians(WIDE_BIAS_SIGMA_DEG_S))

    def set_rate(self, rate_hz: float) -> None:
        """The nominal rate is rate_hz: VQF's time constants count in samples of it. A VQF at that
        rate takes over this one's state (orientation, bias estimate and its uncertainty, rest and
        disturbance detection)."""
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise VqfParamsError(f"rate_hz must be positive and finite, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self._rebuild()

    def _rebuild(self) -> None:
        """A VQF with today's rate and parameters takes over the current one's state."""
        state = self._vqf.state
        self._vqf = self._make_vqf(self._extra)
        self._vqf.state = state

    @property
    def quat(self) -> FloatArray:
        """(4,) current q_earth_sensor wxyz (VQF 9D quaternion)."""
        return np.asarray(self._vqf.getQuat9D(), dtype=np.float64)

    @property
    def initialized(self) -> bool:
        return self._initialized

    @property
    def mag_disturbed(self) -> bool:
        """VQF's magnetic disturbance flag after the last step."""
        return bool(self._vqf.getMagDistDetected())

    @property
    def rest_detected(self) -> bool:
        return bool(self._vqf.getRestDetected())

    @property
    def bias(self) -> FloatArray:
        """(3,) rad/s, VQF's gyroscope bias estimate, sensor frame."""
        b, _sigma = self._vqf.getBiasEstimate()
        return np.asarray(b, dtype=np.float64)

    @property
    def batch_bias(self) -> FloatArray:
        """(N, 3) rad/s, VQF's bias estimate after each sample of the last ``update_batch``."""
        return self._batch_bias

    def update(self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: float) -> FloatArray:
        """One sample: gyr (3,) rad/s, acc (3,) m/s², mag (3,) or None, dt s since the previous one.

        An all-NaN ``mag`` means "no new sample", like None.
        """
        buf = self._buf
        if _is_vec3(gyr) and _is_vec3(acc) and (mag is None or _is_vec3(mag)):
            buf[0] = gyr
            buf[1] = acc
            buf[2] = 0.0 if mag is None else mag
        else:
            buf[0] = check_vec3(gyr, "gyr")
            buf[1] = check_vec3(acc, "acc")
            buf[2] = 0.0 if mag is None else check_mag3(mag)
        if np.isnan(buf[2, 0]) and np.all(np.isnan(buf[2])):
            buf[2] = 0.0  # no new magnetometer sample: VQF ignores [0 0 0]
        flat = buf.reshape(-1)
        if not (math.isfinite(flat.dot(flat)) and isinstance(dt, float) and dt > 0.0 and math.isfinite(dt)):
            check_vec3(gyr, "gyr")
            check_vec3(acc, "acc")
            if mag is not None:
                check_mag3(mag)
            check_dt(dt)
        buf[0] *= dt * self.rate_hz  # VQF integrates gyr·Ts: make that gyr·dt
        self._vqf.update(buf[0], buf[1], buf[2])
        if not self._initialized and np.any(buf[1] != 0.0):
            self._initialized = True
        return self.quat

    def update_batch(
        self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: ArrayLike
    ) -> FloatArray:
        """N samples; NaN magnetometer rows are passed as zeros (ignored by VQF). Returns (N, 4)."""
        g, a, m, d = check_batch(gyr, acc, mag, dt)
        if g.shape[0] == 0:
            self._batch_bias = np.zeros((0, 3))
            return np.empty((0, 4))
        m0 = np.zeros_like(g) if m is None else np.where(np.isnan(m), 0.0, m)
        gs = np.ascontiguousarray(g * (d * self.rate_hz)[:, None])  # as in update: gyr·Ts = rate·dt
        out = self._vqf.updateBatch(gs, a, np.ascontiguousarray(m0))
        self._batch_bias = np.asarray(out["bias"], dtype=np.float64)
        if np.any(a != 0.0):
            self._initialized = True
        return np.asarray(out["quat9D"], dtype=np.float64)
