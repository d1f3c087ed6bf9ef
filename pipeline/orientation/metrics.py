"""Orientation error metrics in the style of the BROAD benchmark.

D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD—A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072. The error quaternion is expressed in the earth
frame, ``q_err = q_est ⊗ q_ref*``; its rotation angle is the total error, its twist about earth z the
heading error and the remaining swing the inclination error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline import quaternion as quat
from pipeline.orientation.base import OrientationInputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class OrientationErrors:
    """RMS errors in degrees over the evaluated samples.

    Attributes:
        total_deg: RMS of the full rotation angle of the (heading-offset-corrected) error.
        heading_deg: RMS of its heading (twist about earth z) part.
        inclination_deg: RMS of its inclination part (independent of any heading offset).
        heading_offset_deg: the constant heading offset removed (0 when not removed).
        n_samples: number of samples evaluated.
    """

    total_deg: float
    heading_deg: float
    inclination_deg: float
    heading_offset_deg: float
    n_samples: int


def error_quat_earth(q_est: ArrayLike, q_ref: ArrayLike) -> FloatArray:
    """Earth-frame error q_est ⊗ q_ref*, (N, 4); inputs (N, 4) q_earth_sensor wxyz, normalised here."""
    return quat.normalize(quat.multiply(quat.normalize(q_est), quat.conjugate(quat.normalize(q_ref))))


def orientation_errors(
    q_est: ArrayLike, q_ref: ArrayLike, valid: ArrayLike, *, remove_heading_offset: bool = True
) -> OrientationErrors:
    """BROAD-style RMS errors over the ``valid`` samples.

    Args:
        q_est: (N, 4) estimated q_earth_sensor wxyz.
        q_ref: (N, 4) reference q_earth_sensor wxyz (may be NaN where ``valid`` is False).
        valid: (N,) bool, samples to evaluate.
        remove_heading_offset: first remove one constant heading offset (the circular mean of the
            per-sample heading error), as BROAD's README asks for 6D filters and for comparing 9D filters
            whose magnetic north differs from the reference's.
    """
    est = np.asarray(q_est, dtype=np.float64)
    ref = np.asarray(q_ref, dtype=np.float64)
    mask = np.asarray(valid, dtype=bool)
    if est.shape != ref.shape or est.ndim != 2 or est.shape[1] != 4 or mask.shape != est.shape[:1]:
        raise OrientationInputError(
            f"q_est {est.shape}, q_ref {ref.shape} must be (N, 4) and valid {mask.shape} must be (N,)"
        )
    if not np.any(mask):
        raise OrientationInputError("valid selects no samples")
    if not np.all(np.isfinite(ref[mask])):
        row = int(np.flatnonzero(mask & ~np.all(np.isfinite(ref), axis=1))[0])
        raise OrientationInputError(f"q_ref row {row} is not finite but marked valid")
    err = error_quat_earth(est[mask], ref[mask])
    offset = 0.0
    if remove_heading_offset:
        psi = quat.heading(quat.canonical(err))
        offset = float(np.arctan2(np.mean(np.sin(psi)), np.mean(np.cos(psi))))
        err = quat.normalize(quat.multiply(quat.rotz(-offset), err))
    w = np.abs(err[:, 0])
    total = 2.0 * np.arccos(np.clip(w, 0.0, 1.0))
    head = 2.0 * np.arctan2(np.abs(err[:, 3]), w)
    incl = 2.0 * np.arccos(np.clip(np.sqrt(err[:, 0] ** 2 + err[:, 3] ** 2), 0.0, 1.0))

    def rms_deg(x: FloatArray) -> float:
        return float(np.degrees(np.sqrt(np.mean(x * x))))

    return OrientationErrors(
        total_deg=rms_deg(total),
        heading_deg=rms_deg(head),
        inclination_deg=rms_deg(incl),
        heading_offset_deg=float(np.degrees(offset)),
        n_samples=int(mask.sum()),
    )
