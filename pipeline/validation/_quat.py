"""Minimal vectorised wxyz quaternion algebra for the validation code (private).

Kept here, not imported from the pipeline, so that the ground truth never shares code with the
estimator it judges. All functions take ``(..., 4)`` arrays, wxyz, Hamilton convention.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def normalize(q: FloatArray) -> FloatArray:
    """Unit quaternions ``(..., 4)``; raises ValueError on a zero-norm quaternion."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0.0):
        raise ValueError("cannot normalise a zero quaternion")
    out: FloatArray = q / n
    return out


def conj(q: FloatArray) -> FloatArray:
    """Conjugate (inverse of a unit quaternion), ``(..., 4)``."""
    out: FloatArray = q * np.array([1.0, -1.0, -1.0, -1.0])
    return out


def mul(p: FloatArray, q: FloatArray) -> FloatArray:
    """Hamilton product ``p ⊗ q``, broadcasting over ``(..., 4)``."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    out: FloatArray = np.stack(
        (
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ),
        axis=-1,
    )
    return out


def rotate(q: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``: ``q ⊗ (0, v) ⊗ q*``."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    out: FloatArray = v + w * t + np.cross(u, t)
    return out


def to_rotvec(q: FloatArray) -> FloatArray:
    """Rotation vectors ``(..., 3)`` in rad (axis times angle, angle in [0, π]) of unit quaternions."""
    q = np.where(q[..., :1] < 0.0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    # angle/s → 2 as s → 0 (small-angle limit), avoiding 0/0
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    out: FloatArray = v * scale
    return out


def slerp(p: FloatArray, q: FloatArray, u: FloatArray) -> FloatArray:
    """Spherical interpolation from ``p`` to ``q`` (both ``(..., 4)``) at fractions ``u (...,)``."""
    dot = np.sum(p * q, axis=-1)
    q = np.where(dot[..., None] < 0.0, -q, q)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    a = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    b = np.where(small, u, np.sin(u * theta) / safe)
    return normalize(a[..., None] * p + b[..., None] * q)
