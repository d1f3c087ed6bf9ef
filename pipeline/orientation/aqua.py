"""AQUA: complementary quaternion filter with separate tilt and heading corrections.

R. G. Valenti, I. Dryanovski, J. Xiao, "Keeping a Good Attitude: A Quaternion-Based Orientation Filter
for IMUs and MARGs", Sensors 15(8):19302-19330, 2015, doi:10.3390/s150819302; thesis section 3.5.

Each sample (``dt`` = h s):
1. prediction, exact exponential of the bias-corrected rate: q ← q ⊗ exp(½ (ω − b) h);
2. accelerometer delta Δq_acc (tilt only, rotates the predicted gravity onto earth "up", Valenti eq. 25),
   scaled towards identity by LERP/SLERP with gain α · f(‖a‖) (adaptive gain factor, Valenti eq. 60:
   1 below 10 % magnitude error, linearly to 0 at 20 %), applied in the earth frame: q ← Δq ⊗ q;
3. magnetometer delta Δq_mag (a rotation about earth z only, so magnetic disturbances never touch roll
   and pitch, Valenti eq. 35) scaled with gain β, applied only when a magnetometer sample arrives and the
   field norm and dip agree with a slowly learned reference (magnetic disturbance rejection).

Extensions (all documented in ``AquaParams``): the accelerometer is low-passed in the estimated earth frame
before the tilt correction (``acc_lp_tau``; the thesis low-passes acc and mag, this does it where linear
accelerations average out, as VQF does), gyroscope bias estimation at rest (as in Valenti's own ROS
``imu_complementary_filter``), an optional integral bias term driven by the corrections, and a rule that
accepts a new, stable magnetic field as the reference after ``mag_new_time`` s.

Defaults were chosen on BROAD (8 trials) and the dfjimu hinge recordings together, on a small grid
(see ``benchmarks/results/broad.md``): α = 0.01 (≈ 1 s), β = 0.0005 (≈ 20 s), ``acc_lp_tau`` = 2 s; the
adaptive gain is implemented but off by default because with the earth-frame low-pass it made BROAD worse
(9D mean 1.33° vs 1.26° at α = 0.01, β = 0.0003, ``acc_lp_tau`` = 3 s).

Rates: α and β are defined per sample at ``ref_rate_hz`` (100 Hz) and converted for every step to
1 − (1 − α)^(h · ref_rate_hz), so the time constant (about 1 / (α · ref_rate_hz) s) does not depend on the
sample rate or on irregular time steps; β uses the time since the previous magnetometer sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from pipeline.orientation import _aqua_kernel as kern
from pipeline.orientation.base import (
    FloatArray,
    OrientationInputError,
    check_batch,
    check_dt,
    check_mag3,
    check_vec3,
)


class AquaParamsError(ValueError):
    """An AquaParams field is out of range."""


def _is_vec3(x: object) -> bool:
    return type(x) is np.ndarray and x.shape == (3,) and x.dtype == np.float64


@dataclass(frozen=True, slots=True)
class AquaParams:
    """AQUA tuning. Gains are per sample at ``ref_rate_hz``; times in s.

    Attributes:
        alpha: accelerometer gain at the reference rate (time constant ≈ 1 / (alpha · ref_rate_hz) s).
        beta: magnetometer gain at the reference rate.
        ref_rate_hz: rate at which alpha and beta are defined.
        gravity: m/s², expected specific-force magnitude at rest.
        adaptive_gain: scale alpha by Valenti's piecewise factor of the relative magnitude error.
        adaptive_lo, adaptive_hi: relative error where the factor starts to fall from 1 / reaches 0.
        slerp_threshold: LERP when the delta's w exceeds this, else SLERP.
        mag_rejection: reject magnetometer samples whose field norm or dip deviates from the reference.
        mag_norm_th: relative field-norm deviation that counts as disturbed.
        mag_dip_th_deg: dip deviation (deg) that counts as disturbed.
        mag_ref_tau: time constant of the reference norm/dip update while undisturbed.
        mag_current_tau: low-pass time constant of the current norm and dip (noise suppression).
        mag_new_time: a deviating field that stays stable this long becomes the new reference.
        mag_min_undisturbed_time: agreement needed before the reference adapts.
        bias_estimation: estimate the gyroscope bias while at rest.
        rest_tau: low-pass time constant of the rest detector.
        rest_th_gyr_deg: deg/s, gyroscope deviation from its low-pass below which the IMU may be at rest.
        rest_th_acc: m/s², accelerometer deviation from its low-pass below which the IMU may be at rest.
        rest_min_t: the rest condition must hold this long.
        bias_tau: time constant of the bias update at rest.
        bias_max_deg: deg/s, clip of each bias component (and the largest rate accepted as "rest").
        acc_lp_tau: s, time constant of a first-order low-pass of the accelerometer in the estimated earth
            frame before the tilt correction (0 = off, plain AQUA); suppresses linear accelerations.
        bias_ki: 1/s², integral bias gain from the acc/mag corrections (Mahony-style PI term; 0 = off).
    """

    alpha: float = 0.01
    beta: float = 0.0005
    ref_rate_hz: float = 100.0
    gravity: float = 9.81
    adaptive_gain: bool = False
    adaptive_lo: float = 0.1
    adaptive_hi: float = 0.2
    slerp_threshold: float = 0.9
    mag_rejection: bool = True
    mag_norm_th: float = 0.1
    mag_dip_th_deg: float = 10.0
    mag_ref_tau: float = 20.0
    mag_current_tau: float = 0.05
    mag_new_time: float = 20.0
    mag_min_undisturbed_time: float = 0.5
    bias_estimation: bool = True
    rest_tau: float = 0.5
    rest_th_gyr_deg: float = 2.0
    rest_th_acc: float = 0.5
    rest_min_t: float = 1.5
    bias_tau: float = 1.0
    bias_max_deg: float = 2.0
    bias_ki: float = 0.0
    acc_lp_tau: float = 2.0

    def __post_init__(self) -> None:
        for name in ("alpha", "beta"):
            v = getattr(self, name)
            if not (0.0 <= v < 1.0):
                raise AquaParamsError(f"AquaParams.{name} must be in [0, 1), got {v!r}")
        positive = (
            "ref_rate_hz",
            "gravity",
            "mag_norm_th",
            "mag_dip_th_deg",
            "rest_th_gyr_deg",
            "rest_th_acc",
        )
        for name in positive:
            v = getattr(self, name)
            if not (v > 0.0 and math.isfinite(v)):
                raise AquaParamsError(f"AquaParams.{name} must be positive and finite, got {v!r}")
        non_negative = (
            "mag_ref_tau", "mag_current_tau", "mag_new_time", "mag_min_undisturbed_time", "rest_tau",
            "rest_min_t", "bias_tau", "bias_max_deg", "bias_ki", "acc_lp_tau",
        )  # fmt: skip
        for name in non_negative:
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise AquaParamsError(f"AquaParams.{name} must be >= 0 and finite, got {v!r}")
        if not (0.0 <= self.adaptive_lo < self.adaptive_hi):
            raise AquaParamsError(
                f"AquaParams.adaptive_lo/adaptive_hi must satisfy 0 <= lo < hi, got "
                f"{self.adaptive_lo!r}, {self.adaptive_hi!r}"
            )
        if not (0.0 <= self.slerp_threshold <= 1.0):
            raise AquaParamsError(
                f"AquaParams.slerp_threshold must be in [0, 1], got {self.slerp_threshold!r}"
            )

    def coefficients(self) -> FloatArray:
        """The (N_COEFF,) float vector the numba kernel reads."""
        c = np.zeros(kern.N_COEFF)
        c[kern.C_LOG1M_ALPHA] = math.log1p(-self.alpha)
        c[kern.C_LOG1M_BETA] = math.log1p(-self.beta)
        c[kern.C_REF_DT] = 1.0 / self.ref_rate_hz
        c[kern.C_GRAVITY] = self.gravity
        c[kern.C_ADAPTIVE] = float(self.adaptive_gain)
        c[kern.C_ADAPT_LO] = self.adaptive_lo
        c[kern.C_ADAPT_HI] = self.adaptive_hi
        c[kern.C_SLERP_TH] = self.slerp_threshold
        c[kern.C_MAG_REJ] = float(self.mag_rejection)
        c[kern.C_MAG_NORM_TH] = self.mag_norm_th
        c[kern.C_MAG_DIP_TH] = math.radians(self.mag_dip_th_deg)
        c[kern.C_MAG_REF_TAU] = self.mag_ref_tau
        c[kern.C_MAG_CUR_TAU] = self.mag_current_tau
        c[kern.C_MAG_NEW_TIME] = self.mag_new_time
        c[kern.C_MAG_MIN_UNDIST] = self.mag_min_undisturbed_time
        c[kern.C_BIAS_EST] = float(self.bias_estimation)
        c[kern.C_REST_TAU] = self.rest_tau
        c[kern.C_REST_TH_GYR] = math.radians(self.rest_th_gyr_deg)
        c[kern.C_REST_TH_ACC] = self.rest_th_acc
        c[kern.C_REST_MIN_T] = self.rest_min_t
        c[kern.C_BIAS_TAU] = self.bias_tau
        c[kern.C_BIAS_MAX] = math.radians(self.bias_max_deg)
        c[kern.C_BIAS_KI] = self.bias_ki
        c[kern.C_ACC_LP_TAU] = self.acc_lp_tau
        return c

    def replace(self, **changes: float | bool) -> AquaParams:
        """A copy with some fields changed (unknown names raise AquaParamsError)."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise AquaParamsError(f"AquaParams has no field(s) {unknown}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return AquaParams(**values)


class AquaFilter:
    """AQUA orientation filter for one IMU; implements ``OrientationFilter`` (module docstring: algorithm).

    Args:
        params: tuning, defaults to ``AquaParams()``.
        rate_hz: nominal sample rate (only informative: AQUA uses each sample's ``dt``).
    """

    def __init__(self, params: AquaParams | None = None, *, rate_hz: float = 100.0) -> None:
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise AquaParamsError(f"rate_hz must be positive and finite, got {rate_hz!r}")
        self.params = params if params is not None else AquaParams()
        self.rate_hz = float(rate_hz)
        self._c = self.params.coefficients()
        self._s = np.zeros(kern.N_STATE)
        # one-row buffers so that per-sample update calls the very kernel batch uses
        self._g1 = np.zeros((1, 3))
        self._a1 = np.zeros((1, 3))
        self._m1 = np.full((1, 3), np.nan)
        self._d1 = np.zeros(1)
        self._q1 = np.zeros((1, 4))
        self._dist1 = np.zeros(1, dtype=np.bool_)
        self._b1 = np.zeros((1, 3))
        self._batch_bias = np.zeros((0, 3))
        self._no_mag = np.zeros((0, 3))
        self.reset()

    def reset(self) -> None:
        """Forget all state; the next sample with a non-zero accelerometer initialises the filter."""
        self._s[:] = 0.0
        self._s[kern.S_Q] = 1.0

    def widen_bias(self, bias: FloatArray, limit_deg_s: float) -> None:
        """Clip the bias estimate to ±limit_deg_s from here on (also the largest rate accepted as
        rest) and start it from ``bias`` (3,) rad/s."""
        self._c[kern.C_BIAS_MAX] = math.radians(limit_deg_s)
        self._s[kern.S_BIAS : kern.S_BIAS + 3] = bias

    def set_rate(self, rate_hz: float) -> None:
        """The nominal rate is rate_hz; AQUA's gains follow each sample's dt already: state kept."""
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise AquaParamsError(f"rate_hz must be positive and finite, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)

    @property
    def quat(self) -> FloatArray:
        """(4,) current q_earth_sensor wxyz (a copy)."""
        return self._s[kern.S_Q : kern.S_Q + 4].copy()

    @property
    def initialized(self) -> bool:
        return bool(self._s[kern.S_INIT] != 0.0)

    @property
    def mag_disturbed(self) -> bool:
        """True when the most recent magnetometer sample was rejected as disturbed."""
        return bool(self._s[kern.S_MAG_DIST] != 0.0)

    @property
    def mag_disturbed_count(self) -> int:
        """Magnetometer samples rejected since the last reset."""
        return int(self._s[kern.S_MAG_DIST_COUNT])

    @property
    def rest_detected(self) -> bool:
        """True when the last step was classified as rest (bias estimation enabled)."""
        return bool(self._s[kern.S_REST] != 0.0)

    @property
    def bias(self) -> FloatArray:
        """(3,) rad/s current gyroscope bias estimate, sensor frame."""
        return self._s[kern.S_BIAS : kern.S_BIAS + 3].copy()

    @property
    def batch_bias(self) -> FloatArray:
        """(N, 3) rad/s, the bias estimate after each sample of the last ``update_batch``."""
        return self._batch_bias

    def update(self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: float) -> FloatArray:
        """One sample: gyr (3,) rad/s, acc (3,) m/s², mag (3,) or None, dt s; returns (4,) q_earth_sensor.

        A (3,) float ndarray takes a fast path (finiteness is checked inside the kernel); anything else is
        converted and checked first. An all-NaN ``mag`` means "no new sample", like None.
        """
        if _is_vec3(gyr) and _is_vec3(acc) and (mag is None or _is_vec3(mag)):
            self._g1[0] = gyr
            self._a1[0] = acc
            self._m1[0] = np.nan if mag is None else mag
        else:
            self._g1[0] = check_vec3(gyr, "gyr")
            self._a1[0] = check_vec3(acc, "acc")
            self._m1[0] = np.nan if mag is None else check_mag3(mag)
        self._d1[0] = dt if isinstance(dt, float) else check_dt(dt)
        bad = kern.aqua_run(
            self._g1, self._a1, self._m1, self._d1, self._c, self._s, self._q1, self._dist1, self._b1
        )
        if bad >= 0:
            # rejected before any state change: find out which input was wrong for the message
            check_vec3(gyr, "gyr")
            check_vec3(acc, "acc")
            if mag is not None:
                check_mag3(mag)
            check_dt(dt)
            raise OrientationInputError("invalid sample")  # pragma: no cover - one check above raises
        q: FloatArray = self._q1[0].copy()
        return q

    def update_batch(
        self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: ArrayLike
    ) -> FloatArray:
        """N samples (see ``OrientationFilter.update_batch``); returns (N, 4) q_earth_sensor."""
        return self.update_batch_with_flags(gyr, acc, mag, dt)[0]

    def update_batch_with_flags(
        self, gyr: ArrayLike, acc: ArrayLike, mag: ArrayLike | None, dt: ArrayLike
    ) -> tuple[FloatArray, np.ndarray[tuple[int], np.dtype[np.bool_]]]:
        """Like ``update_batch`` but also returns (N,) bool ``mag_disturbed`` after each sample."""
        g, a, m, d = check_batch(gyr, acc, mag, dt)
        out = np.empty((g.shape[0], 4))
        dist = np.empty(g.shape[0], dtype=np.bool_)
        bias = np.empty((g.shape[0], 3))
        bad = kern.aqua_run(g, a, self._no_mag if m is None else m, d, self._c, self._s, out, dist, bias)
        if bad >= 0:  # check_batch already rejects what the kernel rejects
            raise OrientationInputError(f"invalid input in row {bad}")
        self._batch_bias = bias
        return out, dist
