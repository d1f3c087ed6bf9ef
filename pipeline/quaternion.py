"""Vectorised unit-quaternion algebra, scalar-first (w, x, y, z).

Conventions (see STYLE.md):
- every quaternion argument is an array of shape (..., 4) in wxyz order; leading dimensions broadcast;
- ``q_earth_sensor`` rotates sensor-frame vectors into the earth frame (ENU, z up):
  ``v_earth = rotate(q_earth_sensor, v_sensor) = to_matrix(q_earth_sensor) @ v_sensor``;
- products follow the Hamilton convention, so ``multiply(q_a_b, q_b_c) = q_a_c``;
- angles are in rad unless a ``degrees`` flag says otherwise.

Functions that interpret a quaternion as a rotation (``rotate``, ``to_matrix``, ``to_rotvec``, ``slerp``,
``angle_between``, ``heading``) raise :class:`NonUnitQuaternionError` when an input norm differs from 1
by more than ``UNIT_TOL``; call :func:`normalize` first for data that drifted.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Largest accepted deviation of a quaternion norm from 1 in the functions that need unit input.
UNIT_TOL = 1e-6

#: Below this rotation angle (rad) the small-angle series are used to avoid 0/0.
_SMALL_ANGLE = 1e-8


class QuaternionShapeError(ValueError):
    """An array does not have the (..., 4) or (..., 3) shape a function needs."""


class NonUnitQuaternionError(ValueError):
    """A quaternion that should be a rotation has a norm different from 1."""


def _as_quat(q: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise QuaternionShapeError(f"{name} must have shape (..., 4) (wxyz), got {arr.shape}")
    return arr


def _as_vec(v: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise QuaternionShapeError(f"{name} must have shape (..., 3), got {arr.shape}")
    return arr


def _check_unit(q: FloatArray, name: str) -> None:
    dev = np.abs(np.sum(q * q, axis=-1) - 1.0)
    # |‖q‖² − 1| ≈ 2 |‖q‖ − 1| for small deviations
    bad = ~(dev <= 2.0 * UNIT_TOL)
    if np.any(bad):
        idx = np.unravel_index(int(np.argmax(bad)), bad.shape) if bad.ndim else ()
        norm = float(np.sqrt(np.sum(q[idx] ** 2)))
        raise NonUnitQuaternionError(f"{name} must be a unit quaternion; index {idx} has norm {norm!r}")


def identity(shape: tuple[int, ...] = ()) -> FloatArray:
    """Identity quaternion(s), shape ``shape + (4,)``."""
    out = np.zeros((*shape, 4))
    out[..., 0] = 1.0
    return out


def multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product p ⊗ q.

    Args:
        p, q: (..., 4) wxyz, broadcast against each other (need not be unit).

    Returns:
        (..., 4) wxyz.
    """
    a = _as_quat(p, "p")
    b = _as_quat(q, "q")
    pw, px, py, pz = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    qw, qx, qy, qz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        (
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ),
        axis=-1,
    )


def conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate (the inverse for unit quaternions): (w, −x, −y, −z), shape (..., 4)."""
    a = _as_quat(q, "q")
    out = a.copy()
    out[..., 1:] *= -1.0
    return out


def normalize(q: ArrayLike) -> FloatArray:
    """Scale each quaternion to unit norm, shape (..., 4).

    Raises:
        ValueError: a quaternion has zero or non-finite norm.
    """
    a = _as_quat(q, "q")
    n = np.sqrt(np.sum(a * a, axis=-1, keepdims=True))
    bad = ~((n > 0.0) & np.isfinite(n))
    if np.any(bad):
        raise ValueError(
            f"q cannot be normalised: {int(np.sum(bad))} quaternion(s) have zero or non-finite norm"
        )
    out: FloatArray = a / n
    return out


def canonical(q: ArrayLike) -> FloatArray:
    """The same rotation with w ≥ 0 (q and −q are one rotation), shape (..., 4)."""
    a = _as_quat(q, "q")
    return np.where(a[..., :1] < 0.0, -a, a)


def rotate(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """Rotate vectors: q ⊗ (0, v) ⊗ q*.

    Args:
        q: (..., 4) unit wxyz, e.g. ``q_earth_sensor``.
        v: (..., 3) vectors in the frame q rotates from (e.g. sensor frame); broadcasts against q.

    Returns:
        (..., 3) rotated vectors (e.g. earth frame).
    """
    a = _as_quat(q, "q")
    x = _as_vec(v, "v")
    _check_unit(a, "q")
    w = a[..., :1]
    u = a[..., 1:]
    # v' = v + 2w (u × v) + 2 u × (u × v)
    t = 2.0 * np.cross(u, x)
    return x + w * t + np.cross(u, t)


def to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix R with ``R @ v_sensor = v_earth`` for ``q = q_earth_sensor``.

    Args:
        q: (..., 4) unit wxyz.

    Returns:
        (..., 3, 3).
    """
    a = _as_quat(q, "q")
    _check_unit(a, "q")
    w, x, y, z = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    r = np.empty((*a.shape[:-1], 3, 3))
    r[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[..., 0, 1] = 2.0 * (x * y - w * z)
    r[..., 0, 2] = 2.0 * (x * z + w * y)
    r[..., 1, 0] = 2.0 * (x * y + w * z)
    r[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[..., 1, 2] = 2.0 * (y * z - w * x)
    r[..., 2, 0] = 2.0 * (x * z - w * y)
    r[..., 2, 1] = 2.0 * (y * z + w * x)
    r[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return r


def from_matrix(R: ArrayLike) -> FloatArray:
    """Unit quaternion (w ≥ 0) of rotation matrices, inverse of :func:`to_matrix`.

    Uses the numerically stable branch selection of Shepperd (1978): the largest of the four
    squared components is computed from the trace, the others from off-diagonal sums.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) wxyz.
    """
    m = np.asarray(R, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise QuaternionShapeError(f"R must have shape (..., 3, 3), got {m.shape}")
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack((tr, m00, m11, m22), axis=-1)
    k = np.argmax(cands, axis=-1)
    # branch w largest
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    b0 = np.stack(
        (0.25 * s0, (m[..., 2, 1] - m[..., 1, 2]) / s0, (m[..., 0, 2] - m[..., 2, 0]) / s0,
         (m[..., 1, 0] - m[..., 0, 1]) / s0),
        axis=-1,
    )  # fmt: skip
    s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    b1 = np.stack(
        ((m[..., 2, 1] - m[..., 1, 2]) / s1, 0.25 * s1, (m[..., 0, 1] + m[..., 1, 0]) / s1,
         (m[..., 0, 2] + m[..., 2, 0]) / s1),
        axis=-1,
    )  # fmt: skip
    s2 = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2.0
    b2 = np.stack(
        ((m[..., 0, 2] - m[..., 2, 0]) / s2, (m[..., 0, 1] + m[..., 1, 0]) / s2, 0.25 * s2,
         (m[..., 1, 2] + m[..., 2, 1]) / s2),
        axis=-1,
    )  # fmt: skip
    s3 = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2.0
    b3 = np.stack(
        ((m[..., 1, 0] - m[..., 0, 1]) / s3, (m[..., 0, 2] + m[..., 2, 0]) / s3,
         (m[..., 1, 2] + m[..., 2, 1]) / s3, 0.25 * s3),
        axis=-1,
    )  # fmt: skip
    kk = k[..., None]
    q = np.where(kk == 0, b0, np.where(kk == 1, b1, np.where(kk == 2, b2, b3)))
    return canonical(normalize(q))


def from_rotvec(rotvec: ArrayLike) -> FloatArray:
    """Quaternion exp(½ r) of rotation vectors r = angle · axis (rad).

    Args:
        rotvec: (..., 3) rad.

    Returns:
        (..., 4) unit wxyz.
    """
    r = _as_vec(rotvec, "rotvec")
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    # sin(θ/2)/θ with its Taylor series 1/2 − θ²/48 near zero
    k = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / safe)
    return np.concatenate((np.cos(half), k * r), axis=-1)


def to_rotvec(q: ArrayLike) -> FloatArray:
    """Rotation vector (angle · axis, angle in [0, π]) of unit quaternions.

    Args:
        q: (..., 4) unit wxyz.

    Returns:
        (..., 3) rad.
    """
    a = canonical(_as_quat(q, "q"))
    _check_unit(a, "q")
    v = a[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, a[..., :1])
    small = s < _SMALL_ANGLE
    safe_s = np.where(small, 1.0, s)
    # θ / sin(θ/2) → 2 / w as θ → 0 (then w ≈ 1, so the division is safe)
    safe_w = np.where(small, a[..., :1], 1.0)
    k = np.where(small, 2.0 / safe_w, angle / safe_s)
    return k * v


def from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> FloatArray:
    """Quaternion rotating by ``angle`` (rad, right-handed) about ``axis``.

    Args:
        axis: (..., 3), any non-zero length (normalised here).
        angle: (...,) rad, broadcast against the leading dimensions of ``axis``.

    Returns:
        (..., 4) unit wxyz.
    """
    ax = _as_vec(axis, "axis")
    n = np.linalg.norm(ax, axis=-1, keepdims=True)
    if np.any(~(n > 0.0)):
        raise ValueError("axis must be non-zero")
    ang = np.asarray(angle, dtype=np.float64)
    lead = np.broadcast_shapes(ax.shape[:-1], ang.shape)
    half = 0.5 * np.broadcast_to(ang, lead)[..., None]
    unit = np.broadcast_to(ax / n, (*lead, 3))
    return np.concatenate((np.cos(half), np.sin(half) * unit), axis=-1)


def rotz(angle: ArrayLike) -> FloatArray:
    """Rotation about the earth z axis (up) by ``angle`` (rad), shape ``angle.shape + (4,)``."""
    ang = np.asarray(angle, dtype=np.float64)
    out = np.zeros((*ang.shape, 4))
    out[..., 0] = np.cos(0.5 * ang)
    out[..., 3] = np.sin(0.5 * ang)
    return out


def heading(q: ArrayLike) -> FloatArray:
    """Heading (yaw about the earth z axis) in rad, in (−π, π].

    Defined by the decomposition ``q = rotz(heading(q)) ⊗ q_incl`` where ``q_incl`` has no z component
    (swing-twist about earth z), the convention of the BROAD benchmark (Laidig et al. 2021,
    doi:10.3390/data6070072). For ``q_earth_sensor`` it is the earth-frame rotation about "up" and
    ``multiply(rotz(-heading(q)), q)`` has zero heading. Undefined (returns 0 or ±π) for pure 180° tilts.

    Args:
        q: (..., 4) unit wxyz.

    Returns:
        (...,) rad.
    """
    a = _as_quat(q, "q")
    _check_unit(a, "q")
    psi = 2.0 * np.arctan2(a[..., 3], a[..., 0])
    # wrap (−2π, 2π] into (−π, π]
    psi = np.where(psi > np.pi, psi - 2.0 * np.pi, psi)
    return np.asarray(np.where(psi <= -np.pi, psi + 2.0 * np.pi, psi))


def slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> FloatArray:
    """Spherical linear interpolation along the shorter arc from q0 (t=0) to q1 (t=1).

    Args:
        q0, q1: (..., 4) unit wxyz.
        t: (...,) interpolation fraction (extrapolates outside [0, 1]); broadcasts.

    Returns:
        (..., 4) unit wxyz.
    """
    a = _as_quat(q0, "q0")
    b = _as_quat(q1, "q1")
    _check_unit(a, "q0")
    _check_unit(b, "q1")
    tt = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)
    dot = np.abs(dot)
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_omega = np.sin(omega)
    near = sin_omega < 1e-6
    safe = np.where(near, 1.0, sin_omega)
    w0 = np.where(near, 1.0 - tt, np.sin((1.0 - tt) * omega) / safe)
    w1 = np.where(near, tt, np.sin(tt * omega) / safe)
    return normalize(w0 * a + w1 * b)


def angle_between(p: ArrayLike, q: ArrayLike, *, degrees: bool = False) -> FloatArray:
    """Rotation angle of p* ⊗ q, in [0, π] (rad) or [0, 180] (deg).

    Args:
        p, q: (..., 4) unit wxyz, broadcast.
        degrees: return degrees instead of radians.

    Returns:
        (...,).
    """
    a = _as_quat(p, "p")
    b = _as_quat(q, "q")
    _check_unit(a, "p")
    _check_unit(b, "q")
    d = multiply(conjugate(a), b)
    ang = 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))
    return np.asarray(np.degrees(ang) if degrees else ang)
