"""Small numba helpers for unit 3-vectors stored as rows of (N, 3) arrays.

The axis state lives on the unit sphere as Cartesian unit vectors, not as the thesis's spherical
(θ, φ): a random walk on the sphere has no pole singularity.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@nb.njit(cache=True)
def rotate(r: FloatArray, v: FloatArray) -> tuple[float, float, float]:
    """r (3, 3) @ v (3,) as three floats (no allocation: for per-sample and per-particle loops)."""
    return (
        r[0, 0] * v[0] + r[0, 1] * v[1] + r[0, 2] * v[2],
        r[1, 0] * v[0] + r[1, 1] * v[1] + r[1, 2] * v[2],
        r[2, 0] * v[0] + r[2, 1] * v[1] + r[2, 2] * v[2],
    )


@nb.njit(cache=True)
def rotate_column(r: FloatArray, c: FloatArray, i: int) -> tuple[float, float, float]:
    """r (3, 3) @ column i of c (3, N) as three floats (a loop over i over it compiles to SIMD code)."""
    return (
        r[0, 0] * c[0, i] + r[0, 1] * c[1, i] + r[0, 2] * c[2, i],
        r[1, 0] * c[0, i] + r[1, 1] * c[1, i] + r[1, 2] * c[2, i],
        r[2, 0] * c[0, i] + r[2, 1] * c[1, i] + r[2, 2] * c[2, i],
    )


@nb.njit(cache=True)
def cross_column(v: FloatArray, c: FloatArray, i: int) -> tuple[float, float, float]:
    """v (3,) × column i of c (3, N) as three floats (a loop over i over it compiles to SIMD code)."""
    return (
        v[1] * c[2, i] - v[2] * c[1, i],
        v[2] * c[0, i] - v[0] * c[2, i],
        v[0] * c[1, i] - v[1] * c[0, i],
    )


@nb.njit(cache=True)
def to_columns(p: FloatArray, out: FloatArray) -> None:
    """out (3, N) := pᵀ for p (N, 3): per-particle loops over contiguous columns compile to SIMD code."""
    for i in range(p.shape[0]):
        out[0, i] = p[i, 0]
        out[1, i] = p[i, 1]
        out[2, i] = p[i, 2]


@nb.njit(cache=True)
def normalize_rows(p: FloatArray) -> None:
    """Normalise every row of ``p`` (N, 3) in place; a zero row becomes (1, 0, 0)."""
    for i in range(p.shape[0]):
        n = math.sqrt(p[i, 0] ** 2 + p[i, 1] ** 2 + p[i, 2] ** 2)
        if n < 1e-12:
            p[i, 0], p[i, 1], p[i, 2] = 1.0, 0.0, 0.0
        else:
            p[i, 0] /= n
            p[i, 1] /= n
            p[i, 2] /= n


@nb.njit(cache=True)
def draw_uniform(p: FloatArray, rng: np.random.Generator) -> None:
    """Fill ``p`` (N, 3) with directions uniform on the unit sphere."""
    for i in range(p.shape[0]):
        for k in range(3):
            p[i, k] = rng.standard_normal()
    normalize_rows(p)


@nb.njit(cache=True)
def draw_around(p: FloatArray, i: int, mean: FloatArray, sigma_rad: float, rng: np.random.Generator) -> None:
    """Row ``i`` of ``p`` := ``mean`` (3,) perturbed by isotropic noise of about ``sigma_rad`` per axis."""
    for k in range(3):
        p[i, k] = mean[k] + sigma_rad * rng.standard_normal()
    n = math.sqrt(p[i, 0] ** 2 + p[i, 1] ** 2 + p[i, 2] ** 2)
    for k in range(3):
        p[i, k] /= n


@nb.njit(cache=True)
def principal_axis(p: FloatArray, w: FloatArray, prev: FloatArray, iterations: int) -> float:
    """Sign-free weighted mean direction of the rows of ``p``; updates ``prev`` (3,) in place.

    The estimate is the principal eigenvector of Σ wᵢ pᵢ pᵢᵀ (j and −j satisfy the hinge constraint
    alike). Power iteration starts from ``prev``, so the returned vector keeps the sign of ``prev``
    (continuity over time): vᵀMv ≥ 0 for a positive semi-definite M.

    Returns the axis spread in rad: asin(sqrt(Σ wᵢ sin²∠(pᵢ, v))), 0 for a point cloud.
    """
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for i in range(p.shape[0]):
        wi = w[i]
        x, y, z = p[i, 0], p[i, 1], p[i, 2]
        m00 += wi * x * x
        m01 += wi * x * y
        m02 += wi * x * z
        m11 += wi * y * y
        m12 += wi * y * z
        m22 += wi * z * z
    vx, vy, vz = prev[0], prev[1], prev[2]
    for _ in range(iterations):
        nx = m00 * vx + m01 * vy + m02 * vz
        ny = m01 * vx + m11 * vy + m12 * vz
        nz = m02 * vx + m12 * vy + m22 * vz
        n = math.sqrt(nx * nx + ny * ny + nz * nz)
        if n < 1e-15:
            break
        vx, vy, vz = nx / n, ny / n, nz / n
    prev[0], prev[1], prev[2] = vx, vy, vz
    lam = (
        m00 * vx * vx + m11 * vy * vy + m22 * vz * vz + 2.0 * (m01 * vx * vy + m02 * vx * vz + m12 * vy * vz)
    )
    trace = m00 + m11 + m22
    rest = 1.0 - lam / trace if trace > 0.0 else 1.0
    rest = min(max(rest, 0.0), 1.0)
    return math.asin(math.sqrt(rest))


@nb.njit(cache=True)
def dominant_direction(m: FloatArray, v: FloatArray) -> float:
    """Principal eigenvector of the symmetric 3×3 ``m`` into ``v`` (3,); returns λ_max / trace(m).

    Used for the warm start: the dominant direction of a sensor's angular rate is, in most knee
    exercises, close to the knee axis in that sensor's frame.
    """
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace <= 0.0:
        return 0.0
    # start from the column of the largest diagonal entry: never orthogonal to the top eigenvector
    k = 0
    if m[1, 1] > m[k, k]:
        k = 1
    if m[2, 2] > m[k, k]:
        k = 2
    vx, vy, vz = m[0, k], m[1, k], m[2, k]
    for _ in range(30):
        nx = m[0, 0] * vx + m[0, 1] * vy + m[0, 2] * vz
        ny = m[1, 0] * vx + m[1, 1] * vy + m[1, 2] * vz
        nz = m[2, 0] * vx + m[2, 1] * vy + m[2, 2] * vz
        n = math.sqrt(nx * nx + ny * ny + nz * nz)
        if n < 1e-300:
            return 0.0
        vx, vy, vz = nx / n, ny / n, nz / n
    v[0], v[1], v[2] = vx, vy, vz
    lam = (
        m[0, 0] * vx * vx
        + m[1, 1] * vy * vy
        + m[2, 2] * vz * vz
        + 2.0 * (m[0, 1] * vx * vy + m[0, 2] * vx * vz + m[1, 2] * vy * vz)
    )
    return float(lam / trace)
