"""Hinge-joint measurement models: residuals and log-likelihoods of the axis particles.

Both take gyroscope rates ``g1``, ``g2`` (3,) rad/s in their own sensor frames and particles
``p1``, ``p2`` (N, 3), unit axis candidates in sensor-1 / sensor-2 coordinates.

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

from pipeline.axis.sphere import rotate

FloatArray = NDArray[np.float64]

SEEL = 0
THESIS = 1
HYBRID = 2
MODEL_NAMES: dict[str, int] = {"seel": SEEL, "thesis": THESIS, "hybrid": HYBRID}


@nb.njit(cache=True)
def seel_loglik(
    p1: FloatArray, p2: FloatArray, g1: FloatArray, g2: FloatArray, inv_two_var: float, out: FloatArray
) -> float:
    """out[i] = −(‖g1×p1ᵢ‖ − ‖g2×p2ᵢ‖)² / (2σ²); returns min over i of the squared residual (rad²/s²)."""
    best = 1e300
    for i in range(p1.shape[0]):
        cx = g1[1] * p1[i, 2] - g1[2] * p1[i, 1]
        cy = g1[2] * p1[i, 0] - g1[0] * p1[i, 2]
        cz = g1[0] * p1[i, 1] - g1[1] * p1[i, 0]
        dx = g2[1] * p2[i, 2] - g2[2] * p2[i, 1]
        dy = g2[2] * p2[i, 0] - g2[0] * p2[i, 2]
        dz = g2[0] * p2[i, 1] - g2[1] * p2[i, 0]
        e = math.sqrt(cx * cx + cy * cy + cz * cz) - math.sqrt(dx * dx + dy * dy + dz * dz)
        e2 = e * e
        out[i] = -e2 * inv_two_var
        if e2 < best:
            best = e2
    return best


@nb.njit(cache=True)
def thesis_loglik(
    p1: FloatArray, p2: FloatArray, d1: FloatArray, d2: FloatArray, inv_two_var: float, out: FloatArray
) -> float:
    """Thesis eq. 3.5 with d1 = g1 − R1ᵀR2 g2 (sensor-1 frame) and d2 = g2 − R2ᵀR1 g1 (sensor-2 frame).

    out[i] = −(‖d1×p1ᵢ‖² + ‖d2×p2ᵢ‖²) / (2σ²); returns the smallest squared residual.
    """
    best = 1e300
    for i in range(p1.shape[0]):
        cx = d1[1] * p1[i, 2] - d1[2] * p1[i, 1]
        cy = d1[2] * p1[i, 0] - d1[0] * p1[i, 2]
        cz = d1[0] * p1[i, 1] - d1[1] * p1[i, 0]
        dx = d2[1] * p2[i, 2] - d2[2] * p2[i, 1]
        dy = d2[2] * p2[i, 0] - d2[0] * p2[i, 2]
        dz = d2[0] * p2[i, 1] - d2[1] * p2[i, 0]
        e2 = cx * cx + cy * cy + cz * cz + dx * dx + dy * dy + dz * dz
        out[i] = -e2 * inv_two_var
        if e2 < best:
            best = e2
    return best


#: below this product of the horizontal lengths of R1 p1 and R2 p2 a particle has no heading of its
#: own (an axis within ~13° of the vertical in either frame): the angle stage's δ stands in
OWN_HEADING_MIN = 0.05


@nb.njit(cache=True)
def own_heading_loglik(
    p1: FloatArray, p2: FloatArray, r1: FloatArray, r2: FloatArray, g1: FloatArray, g2: FloatArray,
    rz: FloatArray, inv_two_var: float, out: FloatArray,
) -> None:  # fmt: skip
    """Thesis eq. 3.5 with each particle's own relative heading; out[i] := its log-likelihood.

    R1, R2 (3, 3) are q_earth_sensor of each sensor (their headings may disagree: no magnetometer).
    For particle i the heading δᵢ turns the horizontal direction of e2 = R2 p2ᵢ onto that of
    e1 = R1 p1ᵢ (the hinge heading correction, per particle). With w = R1 g1 − Rz(δᵢ) R2 g2 the
    relative rate in sensor 1's earth frame and f = Rz(δᵢ) e2, the thesis residual is
    ‖w × e1‖² + ‖w × f‖² (eq. 3.5's z1² + z2², rotated to the earth frame). δᵢ is known modulo π:
    the smaller residual of δᵢ and δᵢ + π counts (the branch is the angle stage's business). ``rz``
    (3, 3) = Rz(δ) of the angle stage stands in for particles without a heading (OWN_HEADING_MIN).

    out[i] = −residual / (2σ²) with inv_two_var = 1/(2σ²) in s²/rad².
    """
    u1x, u1y, u1z = rotate(r1, g1)
    u2x, u2y, u2z = rotate(r2, g2)
    for i in range(p1.shape[0]):
        ax = r1[0, 0] * p1[i, 0] + r1[0, 1] * p1[i, 1] + r1[0, 2] * p1[i, 2]
        ay = r1[1, 0] * p1[i, 0] + r1[1, 1] * p1[i, 1] + r1[1, 2] * p1[i, 2]
        az = r1[2, 0] * p1[i, 0] + r1[2, 1] * p1[i, 1] + r1[2, 2] * p1[i, 2]
        bx = r2[0, 0] * p2[i, 0] + r2[0, 1] * p2[i, 1] + r2[0, 2] * p2[i, 2]
        by = r2[1, 0] * p2[i, 0] + r2[1, 1] * p2[i, 1] + r2[1, 2] * p2[i, 2]
        bz = r2[2, 0] * p2[i, 0] + r2[2, 1] * p2[i, 1] + r2[2, 2] * p2[i, 2]
        nn = math.sqrt((ax * ax + ay * ay) * (bx * bx + by * by))
        if nn > OWN_HEADING_MIN:
            c = (ax * bx + ay * by) / nn
            s = (bx * ay - by * ax) / nn
        else:
            c = rz[0, 0]
            s = rz[1, 0]
        vx = c * u2x - s * u2y
        vy = s * u2x + c * u2y
        fx = c * bx - s * by
        fy = s * bx + c * by
        fz = bz
        best = 1e300
        for br in range(2):
            sg = 1.0 if br == 0 else -1.0  # Rz(π) turns the horizontal parts of v and f
            wx = u1x - sg * vx
            wy = u1y - sg * vy
            wz = u1z - u2z
            gx = sg * fx
            gy = sg * fy
            cx = wy * az - wz * ay
            cy = wz * ax - wx * az
            cz = wx * ay - wy * ax
            dx = wy * fz - wz * gy
            dy = wz * gx - wx * fz
            dz = wx * gy - wy * gx
            e2 = cx * cx + cy * cy + cz * cz + dx * dx + dy * dy + dz * dz
            if e2 < best:
                best = e2
        out[i] = -best * inv_two_var


def seel_residual(g1: FloatArray, g2: FloatArray, j1: FloatArray, j2: FloatArray) -> FloatArray:
    """Vectorised Seel residual for inspection and tests: g (N,3) rad/s, j (3,) or (N,3) → (N,) rad/s."""
    return np.asarray(
        np.linalg.norm(np.cross(g1, j1), axis=-1) - np.linalg.norm(np.cross(g2, j2), axis=-1),
        dtype=np.float64,
    )
