"""Hinge-joint measurement models: residuals and log-likelihoods of the axis particles.

The models take gyroscope rates ``g1``, ``g2`` (3,) rad/s in their own sensor frames and the particles,
unit axis candidates in sensor-1 / sensor-2 coordinates, as columns ``c1``, ``c2`` (3, N)
(``pipeline.axis.sphere.to_columns``): loops over contiguous columns compile to SIMD code, 3x
faster than over (N, 3) rows, with the same numbers.

- ``SEEL``: the orientation-free constraint ‖g1 × j1‖ − ‖g2 × j2‖ = 0 (Seel, Schauer & Raisch 2012,
  thesis eq. 3.2). It needs no orientation estimate and no relative heading.
- ``HYBRID`` (the default): both terms summed, the thesis's scaled by ``AxisParams.hybrid_thesis_weight``:
  Seel's needs no heading, the thesis's keeps the axis observable when thigh and shank rotate about
  the axis in proportion (squats, much of gait), where Seel's alone has a family of solutions. The
  thesis term here takes each particle's own hinge heading (``own_heading_loglik``), not the angle
  stage's δ: before the axis is known δ comes from a wrong axis, and a thesis term built on it
  rewards the axis that made it (a tight, wrong cloud on the real hinge mounted at random). The
  particle filter adds a third term, the hinge in the orientations themselves with one heading
  offset per particle over all recent data (``pipeline.axis.relative``).
- ``THESIS``: the thesis's system, eq. 3.3 / 3.5, with frames explicit (Rₙ = q_earth_sensorₙ):
  z1 = ‖(g1 − R1ᵀR2 g2) × j1‖, z2 = ‖(g2 − R2ᵀR1 g1) × j2‖. It needs the relative orientation, hence a
  good relative heading (magnetometer, or the hinge heading correction).

The residual scale grows with the rate (soft tissue and model error scale with motion):
σ² = σ₀² + (κ·(‖g1‖ + ‖g2‖)/2)².
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.axis.sphere import cross_column, rotate, rotate_column

FloatArray = NDArray[np.float64]

SEEL = 0
THESIS = 1
HYBRID = 2
MODEL_NAMES: dict[str, int] = {"seel": SEEL, "thesis": THESIS, "hybrid": HYBRID}


@nb.njit(cache=True)
def seel_loglik(
    c1: FloatArray, c2: FloatArray, g1: FloatArray, g2: FloatArray, inv_two_var: float, out: FloatArray
) -> float:
    """out[i] = −(‖g1×j1ᵢ‖ − ‖g2×j2ᵢ‖)² / (2σ²); returns min over i of the squared residual (rad²/s²).

    c1, c2: (3, N) the particles as columns (``sphere.to_columns``).
    """
    for i in range(c1.shape[1]):
        cx, cy, cz = cross_column(g1, c1, i)
        dx, dy, dz = cross_column(g2, c2, i)
        e = math.sqrt(cx * cx + cy * cy + cz * cz) - math.sqrt(dx * dx + dy * dy + dz * dz)
        out[i] = e * e
    return _to_loglik(out, inv_two_var)


@nb.njit(cache=True)
def _to_loglik(out: FloatArray, inv_two_var: float) -> float:
    """out[i] := −out[i]·inv_two_var for squared residuals out; returns the smallest residual.

    (Apart from the residual loops, so those stay free of a reduction and compile to SIMD code.)
    """
    best = 1e300
    for i in range(out.shape[0]):
        e2 = out[i]
        if e2 < best:
            best = e2
        out[i] = -e2 * inv_two_var
    return best


@nb.njit(cache=True)
def thesis_loglik(
    c1: FloatArray, c2: FloatArray, d1: FloatArray, d2: FloatArray, inv_two_var: float, out: FloatArray
) -> float:
    """Thesis eq. 3.5 with d1 = g1 − R1ᵀR2 g2 (sensor-1 frame) and d2 = g2 − R2ᵀR1 g1 (sensor-2 frame).

    c1, c2: (3, N) the particles as columns. out[i] = −(‖d1×j1ᵢ‖² + ‖d2×j2ᵢ‖²) / (2σ²); returns the
    smallest squared residual.
    """
    for i in range(c1.shape[1]):
        cx, cy, cz = cross_column(d1, c1, i)
        dx, dy, dz = cross_column(d2, c2, i)
        out[i] = cx * cx + cy * cy + cz * cz + dx * dx + dy * dy + dz * dz
    return _to_loglik(out, inv_two_var)


#: below this product of the horizontal lengths of R1 j1 and R2 j2 a particle has no heading of its
#: own (an axis within ~13° of the vertical in either frame): the angle stage's δ stands in
OWN_HEADING_MIN = 0.05


@nb.njit(cache=True)
def _hinge_residual(
    wx: float, wy: float, wz: float, ax: float, ay: float, az: float, fx: float, fy: float, fz: float
) -> float:
    """‖w × a‖² + ‖w × f‖² (rad²/s²): the thesis residual of one particle and heading branch."""
    cx = wy * az - wz * ay
    cy = wz * ax - wx * az
    cz = wx * ay - wy * ax
    dx = wy * fz - wz * fy
    dy = wz * fx - wx * fz
    dz = wx * fy - wy * fx
    return cx * cx + cy * cy + cz * cz + dx * dx + dy * dy + dz * dz


@nb.njit(cache=True)
def own_heading_loglik(
    c1: FloatArray, c2: FloatArray, r1: FloatArray, r2: FloatArray, g1: FloatArray, g2: FloatArray,
    rz: FloatArray, inv_two_var: float, out: FloatArray,
) -> None:  # fmt: skip
    """Thesis eq. 3.5 with each particle's own relative heading; out[i] := its log-likelihood.

    c1, c2: (3, N) the particles as columns. R1, R2 (3, 3) are q_earth_sensor of each sensor (their
    headings may disagree: no magnetometer). For particle i the heading δᵢ turns the horizontal
    direction of e2 = R2 j2ᵢ onto that of e1 = R1 j1ᵢ (the hinge heading correction, per
    particle). With w = R1 g1 − Rz(δᵢ) R2 g2 the relative rate in sensor 1's earth frame and
    f = Rz(δᵢ) e2, the thesis residual is ‖w × e1‖² + ‖w × f‖² (eq. 3.5's z1² + z2², rotated to the
    earth frame). δᵢ is known modulo π: the smaller residual of δᵢ and δᵢ + π counts (the branch is
    the angle stage's business); Rz(π) turns the horizontal parts of Rz(δᵢ) R2 g2 and f. ``rz``
    (3, 3) = Rz(δ) of the angle stage stands in for particles without a heading (OWN_HEADING_MIN).

    out[i] = −residual / (2σ²) with inv_two_var = 1/(2σ²) in s²/rad².
    """
    u1x, u1y, u1z = rotate(r1, g1)
    u2x, u2y, u2z = rotate(r2, g2)
    wz = u1z - u2z
    cos_d, sin_d = rz[0, 0], rz[1, 0]
    for i in range(c1.shape[1]):
        ax, ay, az = rotate_column(r1, c1, i)
        bx, by, bz = rotate_column(r2, c2, i)
        nn = math.sqrt((ax * ax + ay * ay) * (bx * bx + by * by))
        own = nn > OWN_HEADING_MIN
        c = (ax * bx + ay * by) / nn if own else cos_d
        s = (bx * ay - by * ax) / nn if own else sin_d
        vx = c * u2x - s * u2y
        vy = s * u2x + c * u2y
        fx = c * bx - s * by
        fy = s * bx + c * by
        # branch δᵢ: w = u1 − v and f; branch δᵢ + π: w = u1 + v and −f
        e2_same = _hinge_residual(u1x - vx, u1y - vy, wz, ax, ay, az, fx, fy, bz)
        e2_flip = _hinge_residual(u1x + vx, u1y + vy, wz, ax, ay, az, -fx, -fy, bz)
        best = e2_flip if e2_flip < e2_same else e2_same
        out[i] = -best * inv_two_var


def seel_residual(g1: FloatArray, g2: FloatArray, j1: FloatArray, j2: FloatArray) -> FloatArray:
    """Vectorised Seel residual for inspection and tests: g (N,3) rad/s, j (3,) or (N,3) → (N,) rad/s."""
    return np.asarray(
        np.linalg.norm(np.cross(g1, j1), axis=-1) - np.linalg.norm(np.cross(g2, j2), axis=-1),
        dtype=np.float64,
    )
