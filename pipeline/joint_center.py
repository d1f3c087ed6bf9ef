"""Heading-branch evidence from the accelerometers: both sensors must agree on the knee's acceleration.

The hinge heading δ is only known modulo π from the gyroscopes. In planar motion about a horizontal
axis (squats, seated extensions) without a magnetometer both branches explain the angular rates
equally well: the wrong one describes a shank turned by 180° about the vertical that moves
consistently with the thigh. Its knee, however, does not: seen from sensor n (n = 1, 2), the joint
centre at o_n (sensor-n frame, m) accelerates as

    a_knee = R_n (a_n − Γ_n o_n),   Γ_n = [ω_n]×² + [ω̇_n]×   (Seel, Schauer & Raisch 2012),

with a_n the specific force (m/s², gravity included: it cancels, Rz preserves the vertical) and
ω_n, ω̇_n the rate and its derivative. For branch b both estimates must match after the heading
rotation Rz(δ + bπ) of sensor 2's earth frame:

    R1 a1 − R1Γ1 o1 = Rz(δ + bπ) (R2 a2 − R2Γ2 o2),

linear in (o1, o2). The least-squares residual of each branch over the evidence window is its score;
the wrong branch flips the horizontal part of the knee's acceleration and leaves a residual of the
order of that acceleration. A small ridge keeps the solution finite (any point on the axis is a
joint centre of a hinge).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# columns of a joint-evidence row (written by joint_row), all in each sensor's own earth frame
J_A1 = 0  # 0:3   R1 a1 (m/s²)
J_A2 = 3  # 3:6   R2 a2
J_G1 = 6  # 6:15  R1 Γ1, row-major (1/s²)
J_G2 = 15  # 15:24 R2 Γ2
N_JCOL = 24

RIDGE = 1e-3  # share of the mean diagonal of the normal matrix


@nb.njit(cache=True)
def _gamma(w: FloatArray, wd: FloatArray, out: FloatArray) -> None:
    """out (3, 3) := [w]×² + [wd]× for rate w (3,) rad/s and its derivative wd (3,) rad/s²."""
    x, y, z = w[0], w[1], w[2]
    out[0, 0] = -(y * y + z * z)
    out[0, 1] = x * y - wd[2]
    out[0, 2] = x * z + wd[1]
    out[1, 0] = x * y + wd[2]
    out[1, 1] = -(x * x + z * z)
    out[1, 2] = y * z - wd[0]
    out[2, 0] = x * z - wd[1]
    out[2, 1] = y * z + wd[0]
    out[2, 2] = -(x * x + y * y)


@nb.njit(cache=True)
def joint_row(
    r1: FloatArray, r2: FloatArray, a1: FloatArray, a2: FloatArray, g1: FloatArray, g2: FloatArray,
    gd1: FloatArray, gd2: FloatArray, row: FloatArray,
) -> None:  # fmt: skip
    """Fill one evidence row (N_JCOL,) from R_n = q_earth_sensor_n (3, 3), specific forces a_n (3,)
    m/s², rates g_n (3,) rad/s and their derivatives gd_n (3,) rad/s², all in sensor frames."""
    gam = np.empty((3, 3))
    for n in range(2):
        r = r1 if n == 0 else r2
        a = a1 if n == 0 else a2
        base_a = J_A1 if n == 0 else J_A2
        base_g = J_G1 if n == 0 else J_G2
        _gamma(g1 if n == 0 else g2, gd1 if n == 0 else gd2, gam)
        for i in range(3):
            row[base_a + i] = r[i, 0] * a[0] + r[i, 1] * a[1] + r[i, 2] * a[2]
            for j in range(3):
                row[base_g + 3 * i + j] = r[i, 0] * gam[0, j] + r[i, 1] * gam[1, j] + r[i, 2] * gam[2, j]


@nb.njit(cache=True)
def score_joint_branches(rows: FloatArray, n: int, delta: float, out: FloatArray) -> None:
    """out[b] := mean squared residual (m²/s⁴) of the joint-centre fit of branch b = 0, 1 over the
    first ``n`` rows (n, N_JCOL); δ in rad."""
    jtj = np.empty((6, 6))
    jtd = np.empty(6)
    jac = np.empty((3, 6))
    d = np.empty(3)
    for b in range(2):
        c, s = math.cos(delta + b * math.pi), math.sin(delta + b * math.pi)
        jtj[:, :] = 0.0
        jtd[:] = 0.0
        dd = 0.0
        for k in range(n):
            row = rows[k]
            # Rz applied to sensor 2's earth-frame quantities
            a2x = c * row[J_A2] - s * row[J_A2 + 1]
            a2y = s * row[J_A2] + c * row[J_A2 + 1]
            d[0] = row[J_A1] - a2x
            d[1] = row[J_A1 + 1] - a2y
            d[2] = row[J_A1 + 2] - row[J_A2 + 2]
            for j in range(3):
                g2x = c * row[J_G2 + j] - s * row[J_G2 + 3 + j]
                g2y = s * row[J_G2 + j] + c * row[J_G2 + 3 + j]
                jac[0, j] = row[J_G1 + j]
                jac[1, j] = row[J_G1 + 3 + j]
                jac[2, j] = row[J_G1 + 6 + j]
                jac[0, 3 + j] = -g2x
                jac[1, 3 + j] = -g2y
                jac[2, 3 + j] = -row[J_G2 + 6 + j]
            for i in range(3):
                dd += d[i] * d[i]
            for p in range(6):
                jtd[p] += jac[0, p] * d[0] + jac[1, p] * d[1] + jac[2, p] * d[2]
                for q in range(p, 6):
                    jtj[p, q] += jac[0, p] * jac[0, q] + jac[1, p] * jac[1, q] + jac[2, p] * jac[2, q]
        for p in range(6):
            for q in range(p):
                jtj[p, q] = jtj[q, p]
        lam = RIDGE * (np.trace(jtj) / 6.0 + 1e-12)
        for p in range(6):
            jtj[p, p] += lam
        o = np.linalg.solve(jtj, jtd)
        # residual of the regularised least squares: ‖d‖² − 2 oᵀJᵀd + oᵀJᵀJ o (J without the ridge)
        explained = 0.0
        for p in range(6):
            explained += o[p] * jtd[p]
        for p in range(6):
            explained += lam * o[p] * o[p]
        # ‖d − J o‖² = dd − 2 oᵀJᵀd + oᵀJᵀJ o, and (JᵀJ + λ) o = Jᵀd ⇒ oᵀJᵀJ o = oᵀJᵀd − λ‖o‖²
        out[b] = max(dd - explained, 0.0) / max(n, 1)
