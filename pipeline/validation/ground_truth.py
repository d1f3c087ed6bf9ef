"""Ground truth from optical orientations: knee axis (thesis §3.2.1), hinge angle, reference glitches.

Frames: ``q1``, ``q2`` are ``(N, 4)`` wxyz ``q_ref_sensor`` (sensor → optical reference frame). The
relative orientation ``q_rel = q1⁻¹ ⊗ q2`` maps sensor-2 coordinates into sensor-1 coordinates and does
not depend on the optical frame. For an ideal hinge ``q_rel(t) = rot(j1, θ(t)) ⊗ q_rel(0)``, hence

- ``q_rel(k+1) ⊗ q_rel(k)⁻¹`` is a rotation about ``j1`` (sensor-1 coordinates),
- ``q_rel(k)⁻¹ ⊗ q_rel(k+1)`` is the same rotation about ``j2`` (sensor-2 coordinates),
- the twist of ``q_rel`` about ``j1`` equals ``θ`` plus a constant, and
- ``dθ/dt = j2·ω2 − j1·ω1`` with the gyroscope rates ``ω1``, ``ω2`` in their own sensor frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, filtfilt

from pipeline.validation import _quat
from pipeline.validation.reference import Reference, ReferenceError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class ReferenceAxisParams:
    """Tuning of the thesis's reference-axis algorithm (§3.2.1).

    Attributes:
        order: Butterworth order (thesis: third order).
        cutoff_hz: low-pass cut-off of the zero-phase Butterworth smoothing, Hz (the thesis gives no
            value; 5 Hz keeps knee motion, which lies below ~3 Hz, and removes optical jitter). Clipped
            to 0.8 × Nyquist for low-rate references.
        min_rate_rad_s: smoothed rotation steps slower than this are dropped. The thesis drops rotation
            vectors under 0.01 rad per optical frame at 60 Hz, i.e. 0.6 rad/s; stated as a rate so the
            rule does not change with the reference's sample rate.
    """

    order: int = 3
    cutoff_hz: float = 5.0
    min_rate_rad_s: float = 0.6

    def __post_init__(self) -> None:
        if self.order < 1:
            raise ValueError(f"order must be >= 1, got {self.order}")
        if not self.cutoff_hz > 0.0:
            raise ValueError(f"cutoff_hz must be > 0, got {self.cutoff_hz}")
        if not self.min_rate_rad_s >= 0.0:
            raise ValueError(f"min_rate_rad_s must be >= 0, got {self.min_rate_rad_s}")


def relative_quat(q1: FloatArray, q2: FloatArray) -> FloatArray:
    """``q_rel = q1⁻¹ ⊗ q2`` (N, 4): sensor-2 coordinates → sensor-1 coordinates."""
    return _quat.mul(_quat.conj(q1), q2)


def _check_quats(q1: FloatArray, q2: FloatArray) -> None:
    if q1.ndim != 2 or q1.shape[1] != 4 or q1.shape != q2.shape:
        raise ReferenceError(f"q1 and q2 must both have shape (N, 4), got {q1.shape} and {q2.shape}")


def reference_axis(
    q1: FloatArray,
    q2: FloatArray,
    rate_hz: float,
    *,
    params: ReferenceAxisParams | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Knee axis from optical orientations, thesis §3.2.1.

    Relative orientation changes between consecutive frames → rotation vectors (Rodrigues) →
    zero-phase Butterworth smoothing (``scipy.signal.filtfilt``) → steps below ``min_rate_rad_s``
    dropped → each step's sign aligned with the dominant direction (first singular vector) → average →
    normalise. Frame 1 and frame 2 use the same per-step signs, so ``j1`` and ``j2`` describe the same
    physical axis (``q_rel ⊗ j2 ≈ j1``).

    Args:
        q1, q2: (N, 4) wxyz, sensor → reference frame, uniformly sampled at ``rate_hz``.
        rate_hz: sample rate of the reference, Hz.
        params: algorithm tuning.

    Returns:
        ``(j1, j2)``: (3,) unit axis in sensor-1 and in sensor-2 coordinates, signed so that the largest
        component of ``j1`` is positive.

    Raises:
        ReferenceError: on bad shapes, too few rows for the filter, or no step above the threshold.
    """
    p = params or ReferenceAxisParams()
    _check_quats(q1, q2)
    if not rate_hz > 0.0:
        raise ReferenceError(f"rate_hz must be > 0, got {rate_hz}")
    q_rel = relative_quat(q1, q2)
    d1 = _quat.to_rotvec(_quat.mul(q_rel[1:], _quat.conj(q_rel[:-1])))
    d2 = _quat.to_rotvec(_quat.mul(_quat.conj(q_rel[:-1]), q_rel[1:]))
    cutoff = min(p.cutoff_hz, 0.4 * rate_hz)
    b, a = butter(p.order, cutoff, btype="low", fs=rate_hz)
    pad = 3 * max(len(a), len(b))
    if d1.shape[0] <= pad:
        raise ReferenceError(
            f"need more than {pad + 1} reference rows for the Butterworth filter, got {len(q1)}"
        )
    s1 = np.asarray(filtfilt(b, a, d1, axis=0), dtype=np.float64)
    s2 = np.asarray(filtfilt(b, a, d2, axis=0), dtype=np.float64)
    keep = np.linalg.norm(s1, axis=1) * rate_hz >= p.min_rate_rad_s
    if np.count_nonzero(keep) < 2:
        raise ReferenceError(
            f"no relative rotation faster than min_rate_rad_s={p.min_rate_rad_s} rad/s: "
            "the reference shows no knee motion"
        )
    v1, v2 = s1[keep], s2[keep]
    direction = np.linalg.svd(v1, full_matrices=False)[2][0]
    sign = np.where(v1 @ direction < 0.0, -1.0, 1.0)[:, None]
    j1 = np.mean(sign * v1, axis=0)
    j2 = np.mean(sign * v2, axis=0)
    j1 /= np.linalg.norm(j1)
    j2 /= np.linalg.norm(j2)
    if j1[np.argmax(np.abs(j1))] < 0.0:
        j1, j2 = -j1, -j2
    return j1, j2


def reference_angle(q1: FloatArray, q2: FloatArray, j1: FloatArray) -> FloatArray:
    """Hinge angle: signed twist of ``q_rel = q1⁻¹ ⊗ q2`` about ``j1`` (swing-twist), unwrapped.

    For ``q_rel = rot(j1, θ) ⊗ q0`` the twist is exactly ``θ`` + const (right-hand rule about ``j1``).
    Zero means the twist part of ``q_rel`` vanishes, i.e. the two sensor frames agree about ``j1``.

    Args:
        q1, q2: (N, 4) wxyz, sensor → reference frame.
        j1: (3,) axis in sensor-1 coordinates (normalised here).

    Returns:
        (N,) deg, continuous (unwrapped); the first value lies in [-180, 180).
    """
    _check_quats(q1, q2)
    j = np.asarray(j1, dtype=np.float64)
    if j.shape != (3,) or not np.linalg.norm(j) > 0.0:
        raise ReferenceError(f"j1 must be a non-zero (3,) vector, got {j1!r}")
    j = j / np.linalg.norm(j)
    q_rel = relative_quat(q1, q2)
    twist = 2.0 * np.arctan2(q_rel[:, 1:] @ j, q_rel[:, 0])
    twist = (twist + np.pi) % (2.0 * np.pi) - np.pi
    out: FloatArray = np.degrees(np.unwrap(twist))
    return out


def relative_rate(gyr1: FloatArray, gyr2: FloatArray, j1: FloatArray, j2: FloatArray) -> FloatArray:
    """Hinge rate ``j2·ω2 − j1·ω1`` (N,) rad/s; the derivative of ``reference_angle`` for a hinge.

    Args:
        gyr1, gyr2: (N, 3) rad/s, each in its own sensor frame.
        j1, j2: (3,) unit axis in sensor-1 / sensor-2 coordinates, as from ``reference_axis``.
    """
    out: FloatArray = gyr2 @ j2 - gyr1 @ j1
    return out


def detect_reference_glitches(
    t_ref: FloatArray,
    angle_ref_deg: FloatArray,
    t_imu: FloatArray,
    rate_rad_s: FloatArray,
    *,
    threshold_deg: float = 10.0,
    imu_lag_s: float = 0.0,
) -> BoolArray:
    """Flag reference rows whose step in and step out both disagree with the gyroscopes.

    The rule of the dfjimu README: integrate the relative gyro rate, and flag reference row ``k`` when
    both ``|Δθ_ref(k−1→k) − Δθ_gyr|`` and ``|Δθ_ref(k→k+1) − Δθ_gyr|`` exceed ``threshold_deg``. A single
    step disagreement (a genuine jump followed by agreement) is not flagged; neither are the first and
    last rows.

    Args:
        t_ref: (M,) s, reference times.
        angle_ref_deg: (M,) deg, reference hinge angle (wrapped or unwrapped; steps are wrapped).
        t_imu: (N,) s, IMU times, strictly increasing.
        rate_rad_s: (N,) rad/s, hinge rate from ``relative_rate``, same sign as the reference angle.
        threshold_deg: disagreement that counts as a glitch step, deg.
        imu_lag_s: how much the IMU clock lags the reference (s); IMU time ``t + imu_lag_s`` is
            compared with reference time ``t``.

    Returns:
        (M,) bool, True at glitch rows.
    """
    if angle_ref_deg.shape != t_ref.shape or rate_rad_s.shape != t_imu.shape:
        raise ReferenceError(
            f"shape mismatch: t_ref {t_ref.shape}, angle_ref_deg {angle_ref_deg.shape}, "
            f"t_imu {t_imu.shape}, rate_rad_s {rate_rad_s.shape}"
        )
    dt = np.diff(t_imu)
    integrated = np.concatenate(([0.0], np.cumsum(0.5 * (rate_rad_s[1:] + rate_rad_s[:-1]) * dt)))
    gyr_deg = np.degrees(np.interp(t_ref + imu_lag_s, t_imu, integrated))
    d_ref = np.diff(angle_ref_deg)
    d_ref = (d_ref + 180.0) % 360.0 - 180.0
    err = np.abs(d_ref - np.diff(gyr_deg))
    glitch = np.zeros(t_ref.shape, dtype=np.bool_)
    glitch[1:-1] = (err[:-1] > threshold_deg) & (err[1:] > threshold_deg)
    return glitch


def fill_rows(t: FloatArray, q: FloatArray, bad: BoolArray) -> FloatArray:
    """Replace ``bad`` rows of ``q (N, 4)`` by slerp between the nearest good rows (ends held)."""
    good = np.flatnonzero(~bad)
    if good.size == 0:
        raise ReferenceError("every reference row is flagged bad")
    out = q.copy()
    rows = np.flatnonzero(bad)
    if rows.size == 0:
        return out
    hi = np.searchsorted(good, rows)
    lo_i = good[np.clip(hi - 1, 0, good.size - 1)]
    hi_i = good[np.clip(hi, 0, good.size - 1)]
    span = t[hi_i] - t[lo_i]
    u = np.where(span > 0.0, (t[rows] - t[lo_i]) / np.where(span > 0.0, span, 1.0), 0.0)
    out[rows] = _quat.slerp(q[lo_i], q[hi_i], np.clip(u, 0.0, 1.0))
    return out


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """What the optical reference says, after glitch removal.

    Attributes:
        t: (M,) s, reference times (all rows).
        j1, j2: (3,) reference knee axis in sensor-1 / sensor-2 coordinates.
        angle_deg: (M,) deg, reference hinge angle; NaN at glitch rows.
        glitch: (M,) bool, rows flagged by ``detect_reference_glitches``.
    """

    t: FloatArray
    j1: FloatArray
    j2: FloatArray
    angle_deg: FloatArray
    glitch: BoolArray

    @property
    def glitch_rows(self) -> list[int]:
        return [int(k) for k in np.flatnonzero(self.glitch)]


def ground_truth(
    reference: Reference,
    *,
    t_imu: FloatArray | None = None,
    gyr1: FloatArray | None = None,
    gyr2: FloatArray | None = None,
    axis_params: ReferenceAxisParams | None = None,
    threshold_deg: float = 10.0,
    imu_lag_s: float = 0.0,
) -> GroundTruth:
    """Axis, angle and glitch rows from a reference (and, for glitch detection, the IMU gyroscopes).

    Two passes: a first axis from all rows finds the glitches; glitch rows are bridged by slerp for the
    final axis and set to NaN in the angle (which is unwrapped over the kept rows only). Without
    gyroscopes no glitch detection is done.

    Args:
        reference: optical orientations.
        t_imu: (N,) s; gyr1, gyr2: (N, 3) rad/s, each in its sensor frame (all three or none).
    """
    rate = reference.rate_hz
    j1, j2 = reference_axis(reference.q1, reference.q2, rate, params=axis_params)
    glitch = np.zeros(len(reference), dtype=np.bool_)
    have = [x is not None for x in (t_imu, gyr1, gyr2)]
    if any(have) and not all(have):
        raise ReferenceError("glitch detection needs all of t_imu, gyr1 and gyr2")
    if t_imu is not None and gyr1 is not None and gyr2 is not None:
        angle_all = reference_angle(reference.q1, reference.q2, j1)
        glitch = detect_reference_glitches(
            reference.t,
            angle_all,
            t_imu,
            relative_rate(gyr1, gyr2, j1, j2),
            threshold_deg=threshold_deg,
            imu_lag_s=imu_lag_s,
        )
        if glitch.any():
            q1 = fill_rows(reference.t, reference.q1, glitch)
            q2 = fill_rows(reference.t, reference.q2, glitch)
            j1, j2 = reference_axis(q1, q2, rate, params=axis_params)
    angle = np.full(len(reference), np.nan)
    angle[~glitch] = reference_angle(reference.q1[~glitch], reference.q2[~glitch], j1)
    return GroundTruth(t=reference.t, j1=j1, j2=j2, angle_deg=angle, glitch=glitch)
