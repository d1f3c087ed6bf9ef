"""Numba kernel of the AQUA complementary filter (see ``aqua.py`` for the algorithm and the paper).

The whole filter state lives in one float64 vector and the parameters in another, so that one jitted
function processes a block of samples; the per-sample ``update`` calls it with a block of one, which makes
batch and online results bitwise identical. Index constants below name the vector slots.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

# --- state vector slots -------------------------------------------------------------------------------
S_Q = 0  # 0..3: q_earth_sensor wxyz
S_INIT = 4  # 1 once initialised from an accelerometer sample
S_HEAD_INIT = 5  # 1 once the heading has been set from a magnetometer sample
S_BIAS = 6  # 6..8: gyroscope bias estimate, rad/s, sensor frame
S_GYR_LP = 9  # 9..11: low-passed gyroscope for rest detection, rad/s
S_ACC_LP = 12  # 12..14: low-passed accelerometer for rest detection, m/s²
S_REST_T = 15  # s the rest condition has held
S_REST = 16  # 1 when at rest (last step)
S_MAG_REF_NORM = 17  # reference field norm, mag unit
S_MAG_REF_DIP = 18  # reference dip angle, rad (positive when the field points down)
S_MAG_NORM_LP = 19  # low-passed current field norm
S_MAG_DIP_LP = 20  # low-passed current dip, rad
S_MAG_DT = 21  # s since the last magnetometer sample
S_MAG_DIST = 22  # 1 when the last magnetometer sample was rejected as disturbed
S_MAG_UNDIST_T = 23  # s the field has matched the reference
S_MAG_CAND_NORM = 24  # candidate new reference norm while disturbed
S_MAG_CAND_DIP = 25  # candidate new reference dip, rad
S_MAG_CAND_T = 26  # s the candidate has been stable
S_MAG_DIST_COUNT = 27  # number of magnetometer samples rejected since reset
S_ACC_E_LP = 28  # 28..30: accelerometer low-passed in the (estimated) earth frame, m/s²
N_STATE = 31

# --- coefficient vector slots (derived from AquaParams) ----------------------------------------------
C_LOG1M_ALPHA = 0  # log(1 − α) at the reference rate
C_LOG1M_BETA = 1  # log(1 − β) at the reference rate
C_REF_DT = 2  # s, 1 / reference rate
C_GRAVITY = 3  # m/s²
C_ADAPTIVE = 4  # 1 to scale α by the acceleration-magnitude gain factor
C_ADAPT_LO = 5  # relative magnitude error below which the full gain applies
C_ADAPT_HI = 6  # relative magnitude error at and above which the gain is 0
C_SLERP_TH = 7  # LERP when the delta's w exceeds this, else SLERP
C_MAG_REJ = 8  # 1 to enable magnetic disturbance rejection
C_MAG_NORM_TH = 9  # relative norm deviation threshold
C_MAG_DIP_TH = 10  # rad, dip deviation threshold
C_MAG_REF_TAU = 11  # s, time constant of the reference update
C_MAG_CUR_TAU = 12  # s, time constant of the current norm/dip low-pass
C_MAG_NEW_TIME = 13  # s a stable new field must persist to replace the reference
C_MAG_MIN_UNDIST = 14  # s of agreement before the reference adapts
C_BIAS_EST = 15  # 1 to estimate the gyroscope bias at rest
C_REST_TAU = 16  # s, low-pass time constant of the rest detector
C_REST_TH_GYR = 17  # rad/s
C_REST_TH_ACC = 18  # m/s²
C_REST_MIN_T = 19  # s
C_BIAS_TAU = 20  # s, time constant of the rest bias update
C_BIAS_MAX = 21  # rad/s, clip of each bias component
C_BIAS_KI = 22  # 1/s², integral gain of the correction-driven bias estimate (0 = off)
C_ACC_LP_TAU = 23  # s, earth-frame accelerometer low-pass time constant (0 = off)
N_COEFF = 24


@njit(cache=True, inline="always")
def _qmul(
    aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float
) -> tuple[float, float, float, float]:
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True, inline="always")
def _rotate(
    qw: float, qx: float, qy: float, qz: float, vx: float, vy: float, vz: float
) -> tuple[float, float, float]:
    # v' = v + 2w (u × v) + 2 u × (u × v)
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (
        vx + qw * tx + (qy * tz - qz * ty),
        vy + qw * ty + (qz * tx - qx * tz),
        vz + qw * tz + (qx * ty - qy * tx),
    )


@njit(cache=True, inline="always")
def _rot_to_up(vx: float, vy: float, vz: float) -> tuple[float, float, float, float]:
    """Shortest rotation taking unit vector v to (0, 0, 1); no z component (tilt only).

    Half-angle form of Valenti et al. 2015 eq. (25) (Δq_acc), valid for every v including "down".
    """
    hn = math.sqrt(vx * vx + vy * vy)
    if hn < 1e-12:
        if vz > 0.0:
            return 1.0, 0.0, 0.0, 0.0
        return 0.0, 1.0, 0.0, 0.0
    cw = math.sqrt(max(0.0, 0.5 * (1.0 + vz)))
    sw = math.sqrt(max(0.0, 0.5 * (1.0 - vz)))
    return cw, sw * vy / hn, -sw * vx / hn, 0.0


@njit(cache=True, inline="always")
def _rot_to_north(lx: float, ly: float) -> tuple[float, float, float, float]:
    """Rotation about earth z taking the horizontal direction (lx, ly) to north (0, 1).

    ENU counterpart of Valenti et al. 2015 eq. (35) (Δq_mag), valid for every heading.
    """
    hn = math.sqrt(lx * lx + ly * ly)
    if hn < 1e-12:
        return 1.0, 0.0, 0.0, 0.0
    ux = lx / hn
    uy = ly / hn
    cw = math.sqrt(max(0.0, 0.5 * (1.0 + uy)))
    sw = math.sqrt(max(0.0, 0.5 * (1.0 - uy)))
    if ux < 0.0:
        sw = -sw
    return cw, 0.0, 0.0, sw


@njit(cache=True, inline="always")
def _scale_delta(
    dw: float, dx: float, dy: float, dz: float, gain: float, slerp_th: float
) -> tuple[float, float, float, float]:
    """Interpolate from identity towards Δq by ``gain`` (Valenti et al. 2015 eqs. (28)-(30)).

    LERP + normalise when Δq is close to identity (w > slerp_th), SLERP otherwise. Requires dw ≥ 0.
    """
    if dw > slerp_th:
        w = (1.0 - gain) + gain * dw
        x = gain * dx
        y = gain * dy
        z = gain * dz
    else:
        omega = math.acos(min(1.0, dw))
        so = math.sin(omega)
        if so < 1e-12:
            return 1.0, 0.0, 0.0, 0.0
        k0 = math.sin((1.0 - gain) * omega) / so
        k1 = math.sin(gain * omega) / so
        w = k0 + k1 * dw
        x = k1 * dx
        y = k1 * dy
        z = k1 * dz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@njit(cache=True, inline="always")
def _gain(log1m: float, h: float, ref_dt: float) -> float:
    """Per-step gain 1 − (1 − g)^(h / ref_dt): a gain g defined at the reference rate, adapted to h."""
    return -math.expm1(log1m * (h / ref_dt))


@njit(cache=True, inline="always")
def _lp(h: float, tau: float) -> float:
    """Per-step gain of a first-order low-pass with time constant tau (s); 1 (no filter) for tau ≤ 0."""
    if tau <= 0.0:
        return 1.0
    return -math.expm1(-h / tau)


@njit(cache=True)
def aqua_run(
    gyr: NDArray[np.float64],
    acc: NDArray[np.float64],
    mag: NDArray[np.float64],
    dt: NDArray[np.float64],
    c: NDArray[np.float64],
    s: NDArray[np.float64],
    out_q: NDArray[np.float64],
    out_dist: NDArray[np.bool_],
    out_bias: NDArray[np.float64],
) -> int:
    """Run AQUA over a block of samples, updating ``s`` in place.

    Returns -1 when every row was processed, else the index of the first invalid row (non-finite gyr/acc,
    a magnetometer row that is neither all finite nor all NaN, dt not positive and finite); the state is
    then left as after the previous row and the outputs from that row on are not written.

    Args:
        gyr, acc: (N, 3) rad/s, m/s², sensor frame; finite.
        mag: (N, 3) sensor frame, a NaN row means no new sample; or shape (0, 3) for none at all.
        dt: (N,) s, > 0.
        c: (N_COEFF,) coefficients; s: (N_STATE,) state (modified).
        out_q: (N, 4) q_earth_sensor after each sample; out_dist: (N,) mag_disturbed after each sample;
        out_bias: (N, 3) rad/s, the gyroscope bias estimate after each sample.
    """
    n = gyr.shape[0]
    has_mag = mag.shape[0] == n
    ref_dt = c[C_REF_DT]
    slerp_th = c[C_SLERP_TH]
    for i in range(n):
        h = dt[i]
        if not (h > 0.0 and math.isfinite(h)):
            return i
        gx = gyr[i, 0]
        gy = gyr[i, 1]
        gz = gyr[i, 2]
        ax = acc[i, 0]
        ay = acc[i, 1]
        az = acc[i, 2]
        if not (math.isfinite(gx + gy + gz) and math.isfinite(ax + ay + az)):
            return i
        an = math.sqrt(ax * ax + ay * ay + az * az)
        mag_ok = False
        mx = 0.0
        my = 0.0
        mz = 0.0
        if has_mag:
            mx = mag[i, 0]
            my = mag[i, 1]
            mz = mag[i, 2]
            mag_ok = math.isfinite(mx) and math.isfinite(my) and math.isfinite(mz)
            if not mag_ok and not (math.isnan(mx) and math.isnan(my) and math.isnan(mz)):
                return i
            if mag_ok and mx * mx + my * my + mz * mz <= 0.0:
                mag_ok = False
        s[S_MAG_DT] += h

        if s[S_INIT] == 0.0:
            # initialisation from the first accelerometer (+ magnetometer) sample, thesis: q0 = q_acc q_mag
            if an > 0.0:
                # _rot_to_up(v) maps v to up, so it is q_earth_sensor (zero heading) for a sensor measuring v
                qw, qx, qy, qz = _rot_to_up(ax / an, ay / an, az / an)
                if mag_ok:
                    qw, qx, qy, qz = _first_mag(qw, qx, qy, qz, mx, my, mz, s)
                    s[S_MAG_DT] = 0.0
                s[S_Q] = qw
                s[S_Q + 1] = qx
                s[S_Q + 2] = qy
                s[S_Q + 3] = qz
                s[S_INIT] = 1.0
                for k in range(3):
                    s[S_GYR_LP + k] = gyr[i, k]
                    s[S_ACC_LP + k] = acc[i, k]
                s[S_ACC_E_LP + 2] = an  # the first sample defines "up"
            for k in range(4):
                out_q[i, k] = s[S_Q + k]
            for k in range(3):
                out_bias[i, k] = s[S_BIAS + k]
            out_dist[i] = s[S_MAG_DIST] != 0.0
            continue

        qw = s[S_Q]
        qx = s[S_Q + 1]
        qy = s[S_Q + 2]
        qz = s[S_Q + 3]

        # --- prediction: q ⊗ exp(½ (ω − b) h), exact exponential ------------------------------------
        wx = gx - s[S_BIAS]
        wy = gy - s[S_BIAS + 1]
        wz = gz - s[S_BIAS + 2]
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        half = 0.5 * wn * h
        if half > 1e-12:
            sk = math.sin(half) / wn
            dw = math.cos(half)
            dx = sk * wx
            dy = sk * wy
            dz = sk * wz
        else:
            dw = 1.0
            dx = 0.5 * h * wx
            dy = 0.5 * h * wy
            dz = 0.5 * h * wz
        qw, qx, qy, qz = _qmul(qw, qx, qy, qz, dw, dx, dy, dz)
        qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw /= qn
        qx /= qn
        qy /= qn
        qz /= qn

        # --- rest detection and rest bias estimate --------------------------------------------------
        if c[C_BIAS_EST] != 0.0:
            kr = _lp(h, c[C_REST_TAU])
            dg = 0.0
            da = 0.0
            for k in range(3):
                s[S_GYR_LP + k] += kr * (gyr[i, k] - s[S_GYR_LP + k])
                s[S_ACC_LP + k] += kr * (acc[i, k] - s[S_ACC_LP + k])
                e = gyr[i, k] - s[S_GYR_LP + k]
                dg += e * e
                e = acc[i, k] - s[S_ACC_LP + k]
                da += e * e
            lpn = math.sqrt(s[S_GYR_LP] ** 2 + s[S_GYR_LP + 1] ** 2 + s[S_GYR_LP + 2] ** 2)
            th_g = c[C_REST_TH_GYR]
            if dg < th_g * th_g and da < c[C_REST_TH_ACC] ** 2 and lpn < c[C_BIAS_MAX] + th_g:
                s[S_REST_T] += h
            else:
                s[S_REST_T] = 0.0
            if s[S_REST_T] >= c[C_REST_MIN_T]:
                s[S_REST] = 1.0
                kb = _lp(h, c[C_BIAS_TAU])
                bmax = c[C_BIAS_MAX]
                for k in range(3):
                    b = s[S_BIAS + k] + kb * (s[S_GYR_LP + k] - s[S_BIAS + k])
                    s[S_BIAS + k] = min(bmax, max(-bmax, b))
            else:
                s[S_REST] = 0.0

        # --- accelerometer correction (tilt only) ---------------------------------------------------
        if an > 0.0:
            factor = 1.0
            if c[C_ADAPTIVE] != 0.0:
                # Valenti et al. 2015 eq. (60): piecewise gain factor from the magnitude error
                err = abs(an - c[C_GRAVITY]) / c[C_GRAVITY]
                lo = c[C_ADAPT_LO]
                hi = c[C_ADAPT_HI]
                if err >= hi:
                    factor = 0.0
                elif err > lo:
                    factor = (hi - err) / (hi - lo)
            ex, ey, ez = _rotate(qw, qx, qy, qz, ax, ay, az)
            if c[C_ACC_LP_TAU] > 0.0:
                # first-order low-pass of the earth-frame specific force: linear accelerations of a body
                # whose velocity stays bounded average out, gravity does not (cf. VQF's inertial filter)
                ka = _lp(h, c[C_ACC_LP_TAU])
                ex = s[S_ACC_E_LP] + ka * (ex - s[S_ACC_E_LP])
                ey = s[S_ACC_E_LP + 1] + ka * (ey - s[S_ACC_E_LP + 1])
                ez = s[S_ACC_E_LP + 2] + ka * (ez - s[S_ACC_E_LP + 2])
            en = math.sqrt(ex * ex + ey * ey + ez * ez)
            if factor > 0.0 and en > 0.0:
                alpha = factor * _gain(c[C_LOG1M_ALPHA], h, ref_dt)
                dw, dx, dy, dz = _rot_to_up(ex / en, ey / en, ez / en)
                if c[C_BIAS_KI] != 0.0:
                    _integral_bias(
                        qw, qx, qy, qz, dw, dx, dy, dz, factor * c[C_BIAS_KI] * h, c[C_BIAS_MAX], s
                    )
                dw, dx, dy, dz = _scale_delta(dw, dx, dy, dz, alpha, slerp_th)
                qw, qx, qy, qz = _qmul(dw, dx, dy, dz, qw, qx, qy, qz)
                # keep the low-pass state expressed in the corrected earth frame
                ex, ey, ez = _rotate(dw, dx, dy, dz, ex, ey, ez)
            s[S_ACC_E_LP] = ex
            s[S_ACC_E_LP + 1] = ey
            s[S_ACC_E_LP + 2] = ez

        # --- magnetometer correction (heading only) -------------------------------------------------
        if mag_ok:
            mdt = s[S_MAG_DT]
            s[S_MAG_DT] = 0.0
            if s[S_HEAD_INIT] == 0.0:
                qw, qx, qy, qz = _first_mag(qw, qx, qy, qz, mx, my, mz, s)
            else:
                lx, ly, lz = _rotate(qw, qx, qy, qz, mx, my, mz)
                ln = math.sqrt(lx * lx + ly * ly + lz * lz)
                dip = math.asin(max(-1.0, min(1.0, -lz / ln)))
                disturbed = False
                if c[C_MAG_REJ] != 0.0:
                    disturbed = _mag_disturbed(ln, dip, mdt, c, s)
                if disturbed:
                    s[S_MAG_DIST] = 1.0
                    s[S_MAG_DIST_COUNT] += 1.0
                else:
                    s[S_MAG_DIST] = 0.0
                    beta = _gain(c[C_LOG1M_BETA], mdt, ref_dt)
                    dw, dx, dy, dz = _rot_to_north(lx, ly)
                    if c[C_BIAS_KI] != 0.0:
                        _integral_bias(qw, qx, qy, qz, dw, dx, dy, dz, c[C_BIAS_KI] * mdt, c[C_BIAS_MAX], s)
                    dw, dx, dy, dz = _scale_delta(dw, dx, dy, dz, beta, slerp_th)
                    qw, qx, qy, qz = _qmul(dw, dx, dy, dz, qw, qx, qy, qz)

        qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        s[S_Q] = qw / qn
        s[S_Q + 1] = qx / qn
        s[S_Q + 2] = qy / qn
        s[S_Q + 3] = qz / qn
        for k in range(4):
            out_q[i, k] = s[S_Q + k]
        for k in range(3):
            out_bias[i, k] = s[S_BIAS + k]
        out_dist[i] = s[S_MAG_DIST] != 0.0
    return -1


@njit(cache=True, inline="always")
def _integral_bias(
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    dw: float,
    dx: float,
    dy: float,
    dz: float,
    k: float,
    bmax: float,
    s: NDArray[np.float64],
) -> None:
    """bias ← bias − k · e_sensor, e the correction's rotation vector in the sensor frame (PI extension)."""
    vn = math.sqrt(dx * dx + dy * dy + dz * dz)
    if vn < 1e-15:
        return
    ang = 2.0 * math.atan2(vn, dw)
    ex = ang * dx / vn
    ey = ang * dy / vn
    ez = ang * dz / vn
    sx, sy, sz = _rotate(qw, -qx, -qy, -qz, ex, ey, ez)
    s[S_BIAS] = min(bmax, max(-bmax, s[S_BIAS] - k * sx))
    s[S_BIAS + 1] = min(bmax, max(-bmax, s[S_BIAS + 1] - k * sy))
    s[S_BIAS + 2] = min(bmax, max(-bmax, s[S_BIAS + 2] - k * sz))


@njit(cache=True, inline="always")
def _mag_disturbed(ln: float, dip: float, mdt: float, c: NDArray[np.float64], s: NDArray[np.float64]) -> bool:
    """Magnetic disturbance detection from the field norm and dip (updates the reference in ``s``).

    The reference adapts slowly while the field agrees with it; a different field that stays stable for
    ``C_MAG_NEW_TIME`` s becomes the new reference (a changed environment rather than a passing magnet).
    """
    kc = _lp(mdt, c[C_MAG_CUR_TAU])
    s[S_MAG_NORM_LP] += kc * (ln - s[S_MAG_NORM_LP])
    s[S_MAG_DIP_LP] += kc * (dip - s[S_MAG_DIP_LP])
    cur_n = s[S_MAG_NORM_LP]
    cur_d = s[S_MAG_DIP_LP]
    th_n = c[C_MAG_NORM_TH]
    th_d = c[C_MAG_DIP_TH]
    kref = _lp(mdt, c[C_MAG_REF_TAU])
    ref_n = s[S_MAG_REF_NORM]
    if abs(cur_n - ref_n) < th_n * ref_n and abs(cur_d - s[S_MAG_REF_DIP]) < th_d:
        s[S_MAG_UNDIST_T] += mdt
        if s[S_MAG_UNDIST_T] >= c[C_MAG_MIN_UNDIST]:
            s[S_MAG_REF_NORM] += kref * (cur_n - ref_n)
            s[S_MAG_REF_DIP] += kref * (cur_d - s[S_MAG_REF_DIP])
        s[S_MAG_CAND_NORM] = cur_n
        s[S_MAG_CAND_DIP] = cur_d
        s[S_MAG_CAND_T] = 0.0
        return False
    s[S_MAG_UNDIST_T] = 0.0
    cand_n = s[S_MAG_CAND_NORM]
    if abs(cur_n - cand_n) < th_n * cand_n and abs(cur_d - s[S_MAG_CAND_DIP]) < th_d:
        s[S_MAG_CAND_T] += mdt
        s[S_MAG_CAND_NORM] += kref * (cur_n - cand_n)
        s[S_MAG_CAND_DIP] += kref * (cur_d - s[S_MAG_CAND_DIP])
        if s[S_MAG_CAND_T] >= c[C_MAG_NEW_TIME]:
            s[S_MAG_REF_NORM] = s[S_MAG_CAND_NORM]
            s[S_MAG_REF_DIP] = s[S_MAG_CAND_DIP]
            s[S_MAG_CAND_T] = 0.0
            return False
    else:
        s[S_MAG_CAND_NORM] = cur_n
        s[S_MAG_CAND_DIP] = cur_d
        s[S_MAG_CAND_T] = 0.0
    return True


@njit(cache=True, inline="always")
def _first_mag(
    qw: float, qx: float, qy: float, qz: float, mx: float, my: float, mz: float, s: NDArray[np.float64]
) -> tuple[float, float, float, float]:
    """First magnetometer sample: set the heading outright and learn the reference field norm and dip."""
    lx, ly, lz = _rotate(qw, qx, qy, qz, mx, my, mz)
    ln = math.sqrt(lx * lx + ly * ly + lz * lz)
    dip = math.asin(max(-1.0, min(1.0, -lz / ln)))
    dw, dx, dy, dz = _rot_to_north(lx, ly)
    s[S_HEAD_INIT] = 1.0
    s[S_MAG_REF_NORM] = ln
    s[S_MAG_REF_DIP] = dip
    s[S_MAG_NORM_LP] = ln
    s[S_MAG_DIP_LP] = dip
    s[S_MAG_CAND_NORM] = ln
    s[S_MAG_CAND_DIP] = dip
    s[S_MAG_CAND_T] = 0.0
    s[S_MAG_UNDIST_T] = 0.0
    s[S_MAG_DIST] = 0.0
    return _qmul(dw, dx, dy, dz, qw, qx, qy, qz)
