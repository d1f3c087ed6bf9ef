"""Gauss-Newton refinement of the axis over a window of recent samples (an optimisation move).

The particle filter searches globally but refines slowly: from a uniform prior its cloud needs
seconds of motion to tighten. Seel, Schauer & Raisch (2012) estimate the same axes by least squares
over a data window, which converges within a fraction of a second given varied motion. Here a few
damped Gauss-Newton (Levenberg-Marquardt) steps on Seel's residuals over the last ``W`` informative
samples start from the filter's estimate; when they explain the window better, a share of the
particles is moved to the refined axes (a resample-move step: the cloud keeps exploring, the good
region is found sooner). Residuals are weighted by 1/σ_k, the same rate-dependent scale as the
likelihood.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# columns of the sample window (W, 7)
B_G1 = 0  # 0:3 gyro 1, rad/s, sensor-1 frame
B_G2 = 3  # 3:6 gyro 2, rad/s, sensor-2 frame
B_W = 6  # 1/σ, s/rad


@nb.njit(cache=True)
def _tangent(j: FloatArray, u: FloatArray, v: FloatArray) -> None:
    """u, v := an orthonormal basis of the plane ⟂ unit j."""
    k = 0
    if abs(j[1]) < abs(j[k]):
        k = 1
    if abs(j[2]) < abs(j[k]):
        k = 2
    e = np.zeros(3)
    e[k] = 1.0
    u[0] = j[1] * e[2] - j[2] * e[1]
    u[1] = j[2] * e[0] - j[0] * e[2]
    u[2] = j[0] * e[1] - j[1] * e[0]
    n = math.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2)
    for i in range(3):
        u[i] /= n
    v[0] = j[1] * u[2] - j[2] * u[1]
    v[1] = j[2] * u[0] - j[0] * u[2]
    v[2] = j[0] * u[1] - j[1] * u[0]


@nb.njit(cache=True)
def _norm_cross_and_grad(
    g0: float, g1: float, g2: float, j: FloatArray, u: FloatArray, v: FloatArray
) -> tuple[float, float, float]:
    """‖g × j‖ and its derivatives along the tangent directions u, v of j."""
    cx = g1 * j[2] - g2 * j[1]
    cy = g2 * j[0] - g0 * j[2]
    cz = g0 * j[1] - g1 * j[0]
    n = math.sqrt(cx * cx + cy * cy + cz * cz)
    if n < 1e-9:
        return n, 0.0, 0.0
    du = (cx * (g1 * u[2] - g2 * u[1]) + cy * (g2 * u[0] - g0 * u[2]) + cz * (g0 * u[1] - g1 * u[0])) / n
    dv = (cx * (g1 * v[2] - g2 * v[1]) + cy * (g2 * v[0] - g0 * v[2]) + cz * (g0 * v[1] - g1 * v[0])) / n
    return n, du, dv


@nb.njit(cache=True)
def seel_window_cost(buf: FloatArray, n: int, j1: FloatArray, j2: FloatArray) -> float:
    """Mean squared weighted Seel residual of the first ``n`` window rows for axes j1, j2."""
    if n == 0:
        return 0.0
    s = 0.0
    for k in range(n):
        g = buf[k]
        c1x = g[1] * j1[2] - g[2] * j1[1]
        c1y = g[2] * j1[0] - g[0] * j1[2]
        c1z = g[0] * j1[1] - g[1] * j1[0]
        c2x = g[4] * j2[2] - g[5] * j2[1]
        c2y = g[5] * j2[0] - g[3] * j2[2]
        c2z = g[3] * j2[1] - g[4] * j2[0]
        e = (math.sqrt(c1x * c1x + c1y * c1y + c1z * c1z) - math.sqrt(c2x * c2x + c2y * c2y + c2z * c2z)) * g[
            6
        ]
        s += e * e
    return s / n


@nb.njit(cache=True)
def refine_seel(buf: FloatArray, n: int, j1: FloatArray, j2: FloatArray, iterations: int) -> float:
    """Levenberg-Marquardt on Seel's residuals over the first ``n`` rows of ``buf``; j1, j2 in place.

    Returns the final mean squared weighted residual.
    """
    u1 = np.empty(3)
    v1 = np.empty(3)
    u2 = np.empty(3)
    v2 = np.empty(3)
    jtj = np.empty((4, 4))
    jtr = np.empty(4)
    row = np.empty(4)
    t1 = np.empty(3)
    t2 = np.empty(3)
    lam = 1e-3
    cost = seel_window_cost(buf, n, j1, j2)
    for _ in range(iterations):
        _tangent(j1, u1, v1)
        _tangent(j2, u2, v2)
        jtj[:, :] = 0.0
        jtr[:] = 0.0
        for k in range(n):
            g = buf[k]
            w = g[6]
            n1, a1, b1 = _norm_cross_and_grad(g[0], g[1], g[2], j1, u1, v1)
            n2, a2, b2 = _norm_cross_and_grad(g[3], g[4], g[5], j2, u2, v2)
            r = (n1 - n2) * w
            row[0], row[1], row[2], row[3] = a1 * w, b1 * w, -a2 * w, -b2 * w
            for a in range(4):
                jtr[a] += row[a] * r
                for b in range(4):
                    jtj[a, b] += row[a] * row[b]
        improved = False
        for _try in range(4):
            m = jtj.copy()
            for a in range(4):
                m[a, a] += lam * (jtj[a, a] + 1e-9)
            step = np.linalg.solve(m, -jtr)
            for i in range(3):
                t1[i] = j1[i] + step[0] * u1[i] + step[1] * v1[i]
                t2[i] = j2[i] + step[2] * u2[i] + step[3] * v2[i]
            n1 = math.sqrt(t1[0] ** 2 + t1[1] ** 2 + t1[2] ** 2)
            n2 = math.sqrt(t2[0] ** 2 + t2[1] ** 2 + t2[2] ** 2)
            for i in range(3):
                t1[i] /= n1
                t2[i] /= n2
            new_cost = seel_window_cost(buf, n, t1, t2)
            if new_cost < cost:
                j1[:] = t1
                j2[:] = t2
                cost = new_cost
                lam = max(lam * 0.3, 1e-6)
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
    return cost
