"""Hinge-joint measurement models: residuals and log-likelihoods of the axis particles.

Both take gyroscope rates ``g1``, ``g2`` (3,) rad/s in their own sensor frames and particles
``p1``, ``p2`` (N, 3), unit axis candidates in sensor-1 / sensor-2 coordinates.

- ``SEEL``: the orientation-free constraint ‖g1 × j1‖ − ‖g2 × j2‖ = 0 (Seel, Schauer & Raisch 2012,
  thesis eq. 3.2). It needs no orientation estimate and no relative heading.
- ``HYBRID`` (the default): both terms summed, the thesis's scaled by ``AxisParams.hybrid_thesis_weight``:
  Seel's needs no heading, the thesis's keeps the axis observable when thigh and shank rotate about
  the axis in proportion (squats, much of gait), where Seel's alone has a family of solutions.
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


def seel_residual(g1: FloatArray, g2: FloatArray, j1: FloatArray, j2: FloatArray) -> FloatArray:
    """Vectorised Seel residual for inspection and tests: g (N,3) rad/s, j (3,) or (N,3) → (N,) rad/s."""
    return np.asarray(
        np.linalg.norm(np.cross(g1, j1), axis=-1) - np.linalg.norm(np.cross(g2, j2), axis=-1),
        dtype=np.float64,
    )
