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

The joint centre is near the sensors: each is strapped on thigh or shank, within a few tens of cm
of the knee. The fit keeps (o1, o2) within a ball of ``max_lever_m`` (root-sum-square over both
sensors): in squats the wrong branch can explain the knee's acceleration, but only with lever arms
of 1-2 m (the simulator's truth is 0.2 m each); bounded, its residual grows 1.8-3.2 times (squats
without magnetometer, seeds 0-5, 8 and 13).

The caller low-passes every column alike (pipeline.heading, ≈2 Hz): the equation is linear in the
columns with constant (o1, o2), so it still holds, while skin vibration and the noise of the
differentiated rate drop out. Soft tissue at the movement's own frequencies stays and adds about the
same residual to both branches; besides the two mean residuals the score therefore reports a t
statistic of their per-row difference over N_BLOCKS blocks of the window.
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
BALL_ITERATIONS = 60  # bisection steps on log λ for the lever-arm bound (the interval shrinks by 2⁻⁶⁰)
N_BLOCKS = 8  # blocks of the window for the t statistic of the branch difference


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
def _branch_row(row: FloatArray, c: float, s: float, d: FloatArray, jac: FloatArray) -> None:
    """d (3,) := R1 a1 − Rz R2 a2 and jac (3, 6) := [R1Γ1, −Rz R2Γ2] of one row; Rz has cos c, sin s."""
    d[0] = row[J_A1] - (c * row[J_A2] - s * row[J_A2 + 1])
    d[1] = row[J_A1 + 1] - (s * row[J_A2] + c * row[J_A2 + 1])
    d[2] = row[J_A1 + 2] - row[J_A2 + 2]
    for j in range(3):
        jac[0, j] = row[J_G1 + j]
        jac[1, j] = row[J_G1 + 3 + j]
        jac[2, j] = row[J_G1 + 6 + j]
        jac[0, 3 + j] = -(c * row[J_G2 + j] - s * row[J_G2 + 3 + j])
        jac[1, 3 + j] = -(s * row[J_G2 + j] + c * row[J_G2 + 3 + j])
        jac[2, 3 + j] = -row[J_G2 + 6 + j]


@nb.njit(cache=True)
def bounded_solve(jtj: FloatArray, jtd: FloatArray, lam: float, radius: float, o: FloatArray) -> None:
    """o (k,) := argmin ‖J o − d‖² + λ‖o‖² subject to ‖o‖ ≤ radius, given JᵀJ (k, k) and Jᵀd (k,).

    Inside the ball this is the ridge solution; on its boundary the ridge grows to the λ' ≥ λ with
    ‖o(λ')‖ = radius (the trust-region solution: ‖o(λ')‖ falls monotonically with λ'), found by
    bisection on log λ' in the eigenbasis of JᵀJ.
    """
    s, v = np.linalg.eigh(jtj)
    c = v.T @ jtd
    k = c.shape[0]

    def norm_at(x: float) -> float:
        t = 0.0
        for i in range(k):
            t += (c[i] / (s[i] + x)) ** 2
        return math.sqrt(t)

    x = lam
    if norm_at(x) > radius:
        lo = math.log(max(lam, 1e-300))
        hi = math.log(max(lam, 1e-300) + math.sqrt(c @ c) / radius)  # ‖o‖ ≤ ‖c‖ / λ' there
        for _ in range(BALL_ITERATIONS):
            mid = 0.5 * (lo + hi)
            if norm_at(math.exp(mid)) > radius:
                lo = mid
            else:
                hi = mid
        x = math.exp(hi)
    for p in range(k):
        acc = 0.0
        for i in range(k):
            acc += v[p, i] * c[i] / (s[i] + x)
        o[p] = acc


@nb.njit(cache=True)
def score_joint_branches(rows: FloatArray, n: int, delta: float, max_lever_m: float, out: FloatArray) -> None:
    """Joint-centre fit of branch b = 0, 1 over the first ``n`` rows (n, N_JCOL); δ in rad.

    The lever arms (o1, o2) are kept within ‖(o1, o2)‖ ≤ max_lever_m (m; see the module docstring).

    out (3,): out[b] := mean squared residual (m²/s⁴) of branch b; out[2] := t statistic of the mean
    per-row difference (residual of branch 1 − residual of branch 0) over N_BLOCKS consecutive blocks
    of rows (> 0 favours branch 0). Both residuals share the soft-tissue and model-error part, which
    can dwarf what tells them apart; the t statistic asks whether the difference is consistent over
    the window rather than how large it is against that shared part.
    """
    jtj = np.empty((6, 6))
    jtd = np.empty(6)
    jac = np.empty((3, 6))
    d = np.empty(3)
    o = np.empty((2, 6))
    cs = np.empty((2, 2))  # cos, sin of δ + bπ
    for b in range(2):
        cs[b, 0] = math.cos(delta + b * math.pi)
        cs[b, 1] = math.sin(delta + b * math.pi)
    for b in range(2):
        c, s = cs[b, 0], cs[b, 1]
        jtj[:, :] = 0.0
        jtd[:] = 0.0
        for k in range(n):
            _branch_row(rows[k], c, s, d, jac)
            for p in range(6):
                jtd[p] += jac[0, p] * d[0] + jac[1, p] * d[1] + jac[2, p] * d[2]
                for q in range(p, 6):
                    jtj[p, q] += jac[0, p] * jac[0, q] + jac[1, p] * jac[1, q] + jac[2, p] * jac[2, q]
        for p in range(6):
            for q in range(p):
                jtj[p, q] = jtj[q, p]
        lam = RIDGE * (np.trace(jtj) / 6.0 + 1e-12)
        bounded_solve(jtj, jtd, lam, max_lever_m, o[b])
    # per-row residuals of both fits, and block means of their difference
    blocks = np.zeros(N_BLOCKS)
    counts = np.zeros(N_BLOCKS)
    tot = np.zeros(2)
    per_block = max(n // N_BLOCKS, 1)
    for k in range(n):
        blk = min(k // per_block, N_BLOCKS - 1)
        counts[blk] += 1.0
        for b in range(2):
            _branch_row(rows[k], cs[b, 0], cs[b, 1], d, jac)
            e = 0.0
            for i in range(3):
                r = d[i]
                for p in range(6):
                    r -= jac[i, p] * o[b, p]
                e += r * r
            tot[b] += e
            blocks[blk] += e if b == 1 else -e
    out[0] = tot[0] / max(n, 1)
    out[1] = tot[1] / max(n, 1)
    out[2] = 0.0
    if n >= N_BLOCKS * 2:
        for i in range(N_BLOCKS):
            blocks[i] /= counts[i]
        mean = 0.0
        for i in range(N_BLOCKS):
            mean += blocks[i] / N_BLOCKS
        var = 0.0
        for i in range(N_BLOCKS):
            var += (blocks[i] - mean) ** 2 / (N_BLOCKS - 1)
        out[2] = mean / math.sqrt(var / N_BLOCKS + 1e-300)
