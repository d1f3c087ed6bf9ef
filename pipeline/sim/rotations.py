"""Vectorised rotation matrices for the simulator (``R_a_b`` maps b-frame vectors into frame a)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline import quaternion as quat

FloatArray = NDArray[np.float64]


def _axis_rotation(angle: ArrayLike, i: int, j: int) -> FloatArray:
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((*a.shape, 3, 3))
    k = 3 - i - j
    r[..., k, k] = 1.0
    r[..., i, i] = c
    r[..., j, j] = c
    r[..., i, j] = -s
    r[..., j, i] = s
    return r


def rot_x(angle: ArrayLike) -> FloatArray:
    """Right-handed rotation about x by ``angle`` (rad), shape ``angle.shape + (3, 3)``."""
    return _axis_rotation(angle, 1, 2)


def rot_y(angle: ArrayLike) -> FloatArray:
    """Right-handed rotation about y by ``angle`` (rad), shape ``angle.shape + (3, 3)``."""
    return _axis_rotation(angle, 2, 0)


def rot_z(angle: ArrayLike) -> FloatArray:
    """Right-handed rotation about z by ``angle`` (rad), shape ``angle.shape + (3, 3)``."""
    return _axis_rotation(angle, 0, 1)


def exp_so3(rotvec: ArrayLike) -> FloatArray:
    """Rotation matrices exp([r]×) of rotation vectors r (rad), (..., 3) → (..., 3, 3)."""
    return quat.to_matrix(quat.from_rotvec(rotvec))


def log_so3(R: ArrayLike) -> FloatArray:
    """Rotation vectors (rad, angle in [0, π]) of rotation matrices, (..., 3, 3) → (..., 3).

    Uses the skew part and the trace (atan2), so small angles keep full relative precision.
    """
    m = np.asarray(R, dtype=np.float64)
    s = 0.5 * np.stack(
        (m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]), -1
    )
    sin_a = np.linalg.norm(s, axis=-1, keepdims=True)
    cos_a = 0.5 * (np.trace(m, axis1=-2, axis2=-1)[..., None] - 1.0)
    angle = np.arctan2(sin_a, cos_a)
    big = angle > 3.0  # near π the skew part loses the axis: go through the quaternion
    k = np.where(sin_a > 1e-12, angle / np.where(sin_a > 1e-12, sin_a, 1.0), 1.0)
    out = k * s
    if np.any(big):
        out = np.where(big, quat.to_rotvec(quat.from_matrix(m)), out)
    return out


def random_rotation(rng: np.random.Generator) -> FloatArray:
    """A uniformly distributed random rotation matrix (3, 3)."""
    q = rng.normal(size=4)
    return quat.to_matrix(q / np.linalg.norm(q))


def matrices_to_quats(R: ArrayLike) -> FloatArray:
    """Sign-continuous wxyz quaternions of a time series of rotation matrices, (N, 3, 3) → (N, 4).

    The first quaternion has w ≥ 0; each next one takes the sign closer to its predecessor.
    """
    q = quat.from_matrix(R)
    if q.shape[0] > 1:
        flip = np.sum(q[1:] * q[:-1], axis=-1) < 0.0
        sign = np.concatenate(([1.0], np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)))
        q = q * sign[:, None]
    return q
