"""Eq. 3.9 of the thesis (the knee angle from the axis and two orientations) and the small rotation
helpers the compiled angle stage uses; R v_sensor = v_earth throughout, angles in rad."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@nb.njit(cache=True)
def quat_to_matrix(q: FloatArray, r: FloatArray) -> None:
    """r (3, 3) := rotation matrix of the unit quaternion q (4,) wxyz (R v_sensor = v_earth)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@nb.njit(cache=True)
def rotz_matrix(angle: float, rz: FloatArray) -> None:
    """rz (3, 3) := rotation by ``angle`` (rad) about the earth's vertical z."""
    c, s = math.cos(angle), math.sin(angle)
    rz[0, 0], rz[0, 1], rz[0, 2] = c, -s, 0.0
    rz[1, 0], rz[1, 1], rz[1, 2] = s, c, 0.0
    rz[2, 0], rz[2, 1], rz[2, 2] = 0.0, 0.0, 1.0


@nb.njit(cache=True)
def matvec(r: FloatArray, v: FloatArray, out: FloatArray) -> None:
    for i in range(3):
        out[i] = r[i, 0] * v[0] + r[i, 1] * v[1] + r[i, 2] * v[2]


@nb.njit(cache=True)
def rotz(angle: float, v: FloatArray, out: FloatArray) -> None:
    c, s = math.cos(angle), math.sin(angle)
    x, y = v[0], v[1]
    out[0] = c * x - s * y
    out[1] = s * x + c * y
    out[2] = v[2]


@nb.njit(cache=True)
def wrap_pi(a: float) -> float:
    """An angle (rad) wrapped to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=True)
def c_basis(j: FloatArray) -> int:
    """The basis axis (0, 1, 2) least aligned with j: eq. 3.9's arbitrary c is built from it."""
    k = 0
    if abs(j[1]) < abs(j[k]):
        k = 1
    if abs(j[2]) < abs(j[k]):
        k = 2
    return k


@nb.njit(cache=True)
def _c_vector(j: FloatArray, k: int, c: FloatArray) -> None:
    """c := unit vector ⟂ j built from basis axis k (eq. 3.9's arbitrary c)."""
    e0, e1, e2 = 0.0, 0.0, 0.0
    if k == 0:
        e0 = 1.0
    elif k == 1:
        e1 = 1.0
    else:
        e2 = 1.0
    cx = j[1] * e2 - j[2] * e1
    cy = j[2] * e0 - j[0] * e2
    cz = j[0] * e1 - j[1] * e0
    n = math.sqrt(cx * cx + cy * cy + cz * cz)
    c[0], c[1], c[2] = cx / n, cy / n, cz / n


@nb.njit(cache=True)
def eq39_angle(r1: FloatArray, r2c: FloatArray, j1: FloatArray, j2s: FloatArray, work: FloatArray) -> float:
    """α_m (rad): signed angle from R1(j1×c₁) to R2c(j2s×c₂) about the mean earth axis (eq. 3.9).

    ``r2c`` is the heading-corrected sensor-2 orientation, ``j2s`` = s·j2 signed so R1 j1 ≈ R2c j2s.
    ``work`` is a (6, 3) scratch array. c_n is built from ``c_basis(j_n)``.
    """
    return eq39_angle_c(r1, r2c, j1, j2s, c_basis(j1), c_basis(j2s), work)


@nb.njit(cache=True)
def eq39_angle_c(
    r1: FloatArray, r2c: FloatArray, j1: FloatArray, j2s: FloatArray, k1: int, k2: int, work: FloatArray
) -> float:
    """``eq39_angle`` with c₁, c₂ built from the basis axes k1, k2.

    Another c shifts α_m by a constant: the zero pose, evaluated with the same c, takes it out.
    """
    c1, c2, v1, v2, a, tmp = work[0], work[1], work[2], work[3], work[4], work[5]
    _c_vector(j1, k1, c1)
    _c_vector(j2s, k2, c2)
    tmp[0] = j1[1] * c1[2] - j1[2] * c1[1]
    tmp[1] = j1[2] * c1[0] - j1[0] * c1[2]
    tmp[2] = j1[0] * c1[1] - j1[1] * c1[0]
    matvec(r1, tmp, v1)
    tmp[0] = j2s[1] * c2[2] - j2s[2] * c2[1]
    tmp[1] = j2s[2] * c2[0] - j2s[0] * c2[2]
    tmp[2] = j2s[0] * c2[1] - j2s[1] * c2[0]
    matvec(r2c, tmp, v2)
    matvec(r1, j1, a)
    matvec(r2c, j2s, tmp)
    for i in range(3):
        a[i] += tmp[i]
    na = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    if na < 1e-9:
        return 0.0
    cx = v1[1] * v2[2] - v1[2] * v2[1]
    cy = v1[2] * v2[0] - v1[0] * v2[2]
    cz = v1[0] * v2[1] - v1[1] * v2[0]
    sin_part = (cx * a[0] + cy * a[1] + cz * a[2]) / na
    cos_part = v1[0] * v2[0] + v1[1] * v2[1] + v1[2] * v2[2]
    return math.atan2(sin_part, cos_part)
