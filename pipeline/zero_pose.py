"""The zero pose (a pose of known angle, standing straight = 0°): still windows, the automatic zero
from the first still period at the start, a requested zero, and eq. 3.9 evaluated at the zero pose."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.angle_state import (
    A_ALPHA_INIT,
    A_ANCHOR,
    A_ANCHOR_PENDING,
    A_AUTO_ACTIVE,
    A_BIAS,
    A_CUR_N,
    A_CUR_T0,
    A_DELTA_FULL,
    A_FLEX,
    A_FLEX_FROZEN,
    A_FLEX_LOCKED,
    A_FLEX_NEG,
    A_FLEX_POS,
    A_LAST_END,
    A_LAST_N,
    A_LOCK_NEG,
    A_LOCK_POS,
    A_PREV_T,
    A_REST_N,
    A_SIGN,
    A_T,
    A_T_CONV,
    A_ZERO_KIND,
    A_ZERO_REQ,
    CUR1,
    CUR2,
    EV_ZERO_POSE,
    GRAVITY_M_S2,
    K_STILL_ACC,
    K_STILL_GYR,
    K_ZP_AUTO,
    K_ZP_AUTO_WITHIN,
    K_ZP_WINDOW,
    LAST1,
    LAST2,
    ZQ1,
    ZQ2,
)
from pipeline.eq39 import (
    eq39_angle,
    matvec,
    quat_to_matrix,
    rotz_matrix,
)

FloatArray = NDArray[np.float64]

#: the zero pose's own hinge heading needs both views of the axis this far from vertical (the
#: horizontal part of the unit axis, ≈ sin 17°); nearer vertical, today's δ stands in
ZERO_HEADING_MIN_H = 0.3
#: ... and an axis converged this long (s): a just-converged axis can still be 10-20° off, and
#: switching between the two headings as convergence came and went made a 12-s squat recording
#: (9D, soft tissue, seed 2) read up to 50° off for half a second (RMSE 0.7 → 4.3°)
ZERO_HEADING_AFTER_S = 3.0


@nb.njit(cache=True)
def zero_heading_own(st: FloatArray) -> bool:
    """Whether the zero pose is evaluated with its own hinge heading (zero_pose_angle): the axis
    converged ZERO_HEADING_AFTER_S ago, and the sensors have not slipped since the zero pose (with a
    re-initialisation the axes are those of a new mounting, meaningless in the zero pose's
    orientations; the angle is carried over the slip instead, see note_reinitialisation)."""
    return bool(st[A_T_CONV] >= ZERO_HEADING_AFTER_S and st[A_FLEX_FROZEN] == 0.0)


@nb.njit(cache=True)
def zero_pose_angle(
    zq: FloatArray, rz: FloatArray, j1: FloatArray, j2s: FloatArray, work: FloatArray, own: bool
) -> float:
    """Eq. 3.9 at the zero pose (rad), with today's axes and the zero pose's own hinge heading.

    The heading offset between the two filters' earth frames at the zero pose is the one that makes
    R1 j1 and Rz(δ₀) R2 j2s point the same way horizontally there. Evaluating the zero pose with it,
    not with today's δ, keeps the zero fixed when a filter's heading moves after it: gyro drift
    without magnetometer, a disturbed field, or magnetometers that swung a filter's north before
    they were dropped. ``rz`` (3, 3) = Rz(today's δ), used where the axis is near vertical at the
    zero pose (the heading of a vertical axis says nothing).
    """
    r0 = np.empty((3, 3))
    q2 = np.empty((3, 3))
    r2 = np.empty((3, 3))
    quat_to_matrix(zq[ZQ1], r0)
    quat_to_matrix(zq[ZQ2], q2)
    h1, h2 = work[0], work[1]
    matvec(r0, j1, h1)
    matvec(q2, j2s, h2)
    n1 = math.sqrt(h1[0] * h1[0] + h1[1] * h1[1])
    n2 = math.sqrt(h2[0] * h2[0] + h2[1] * h2[1])
    if not own or min(n1, n2) < ZERO_HEADING_MIN_H:
        r2[:, :] = rz @ q2
    else:
        rz0 = np.empty((3, 3))
        rotz_matrix(math.atan2(h1[1], h1[0]) - math.atan2(h2[1], h2[0]), rz0)
        r2[:, :] = rz0 @ q2
    return eq39_angle(r0, r2, j1, j2s, work)


@nb.njit(cache=True)
def _accumulate(zq: FloatArray, row: int, q: FloatArray) -> None:
    ref = zq[row]
    d = ref[0] * q[0] + ref[1] * q[1] + ref[2] * q[2] + ref[3] * q[3]
    sgn = -1.0 if d < 0.0 else 1.0
    for k in range(4):
        ref[k] += sgn * q[k]


@nb.njit(cache=True)
def _set_zero(zq: FloatArray, src1: int, src2: int) -> None:
    for row_out, row_in in ((ZQ1, src1), (ZQ2, src2)):
        n = math.sqrt(zq[row_in, 0] ** 2 + zq[row_in, 1] ** 2 + zq[row_in, 2] ** 2 + zq[row_in, 3] ** 2)
        for k in range(4):
            zq[row_out, k] = zq[row_in, k] / n


#: s, how fast each sensor's ‖acc‖ at rest follows its readings while its gyroscopes are still
REST_NORM_TAU_S = 1.0
#: m/s², how far from g the ‖acc‖ at rest may go: beyond, it is no accelerometer offset
REST_NORM_MAX_OFF = 2.0


@nb.njit(cache=True)
def still_step(
    gyr_lim: float, acc_lim: float, rest: FloatArray, dt: float,
    g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray,
) -> bool:  # fmt: skip
    """Both sensors still: every rate norm below ``gyr_lim`` (rad/s) and each ‖acc‖ within
    ``acc_lim`` (m/s²) of that sensor's ‖acc‖ at rest, ``rest`` (2,) m/s², which starts at g and
    follows the readings (time constant REST_NORM_TAU_S, within REST_NORM_MAX_OFF of g) while the
    gyroscopes are still; it is updated here, after the test, with the row's interval dt (s).

    An accelerometer offset b reads g off by about b's share along gravity at rest (the MPU-9250
    allows ±0.8 m/s² per axis): compared with g itself, 1 m/s² in a random direction left the
    standing start of simulated seated extensions never still on one sensor (0.58-0.83 m/s² off),
    and the automatic zero took the seated rest (BENCHMARKS.md, session 27).
    """
    lim2 = gyr_lim * gyr_lim
    if g1[0] ** 2 + g1[1] ** 2 + g1[2] ** 2 > lim2 or g2[0] ** 2 + g2[1] ** 2 + g2[2] ** 2 > lim2:
        return False
    n1 = math.sqrt(a1[0] ** 2 + a1[1] ** 2 + a1[2] ** 2)
    n2 = math.sqrt(a2[0] ** 2 + a2[1] ** 2 + a2[2] ** 2)
    still = abs(n1 - rest[0]) < acc_lim and abs(n2 - rest[1]) < acc_lim
    gain = min(1.0, max(dt, 0.0) / REST_NORM_TAU_S)
    for i, n in ((0, n1), (1, n2)):
        r = rest[i] + gain * (n - rest[i])
        rest[i] = min(max(r, GRAVITY_M_S2 - REST_NORM_MAX_OFF), GRAVITY_M_S2 + REST_NORM_MAX_OFF)
    return bool(still)


@nb.njit(cache=True)
def still_rows(
    gyr_lim: float, acc_lim: float, rest: FloatArray, t_prev: float, t: FloatArray,
    g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray,
) -> NDArray[np.bool_]:  # fmt: skip
    """``still_step`` row by row over t (N,) s, rates g (N, 3) and specific forces a (N, 3); t_prev
    (s, NaN: none) is the time of the row before these. Returns (N,) bool."""
    out = np.zeros(t.shape[0], dtype=np.bool_)
    prev = t_prev
    for k in range(t.shape[0]):
        dt = t[k] - prev if prev == prev else 0.0
        prev = t[k]
        out[k] = still_step(gyr_lim, acc_lim, rest, dt, g1[k], g2[k], a1[k], a2[k])
    return out


@nb.njit(cache=True)
def is_still(
    cfg: FloatArray, st: FloatArray, dt: float, g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray
) -> bool:
    """Both sensors still (``still_step`` with the angle stage's limits and its A_REST_N)."""
    return still_step(cfg[K_STILL_GYR], cfg[K_STILL_ACC], st[A_REST_N : A_REST_N + 2], dt, g1, g2, a1, a2)


@nb.njit(cache=True)
def select_zero(st: FloatArray, zq: FloatArray, q1: FloatArray, q2: FloatArray, cur_dur: float) -> None:
    """Explicit zero pose: the current still window if it lasts ≥ 0.3 s, else the last one if it
    ended less than a second ago (the button pressed just after the patient moved), else the pose now."""
    if st[A_CUR_N] > 0.0 and cur_dur >= 0.3:
        _set_zero(zq, CUR1, CUR2)
    elif st[A_LAST_N] > 0.0 and st[A_PREV_T] - st[A_LAST_END] < 1.0:
        _set_zero(zq, LAST1, LAST2)
    else:
        zq[ZQ1, :] = q1
        zq[ZQ2, :] = q2
    st[A_ZERO_KIND] = 3.0
    st[A_AUTO_ACTIVE] = 0.0


@nb.njit(cache=True)
def apply_zero_request(
    st: FloatArray, zq: FloatArray, q1: FloatArray, q2: FloatArray, j1: FloatArray, j2: FloatArray
) -> float:
    """Set the zero pose now (between samples, from the last sample's q1, q2); returns the new bias (deg).

    The next sample reports the ``zero_pose_set`` event and restarts the angle from the new zero.
    """
    cur_dur = st[A_PREV_T] - st[A_CUR_T0] + 0.01 if st[A_CUR_N] > 0.0 else 0.0
    select_zero(st, zq, q1, q2, cur_dur)
    st[A_ZERO_REQ] = 2.0
    rz = np.empty((3, 3))
    rotz_matrix(st[A_DELTA_FULL], rz)
    j2s = st[A_SIGN] * j2
    alpha_0 = zero_pose_angle(zq, rz, j1, j2s, np.empty((6, 3)), zero_heading_own(st))
    st[A_BIAS] = -math.degrees(st[A_FLEX] * alpha_0)
    return float(st[A_BIAS])


@nb.njit(cache=True)
def track_zero_pose(
    cfg: FloatArray, st: FloatArray, zq: FloatArray, t: float, still: bool, q1: FloatArray, q2: FloatArray
) -> int:
    """Still-window bookkeeping, automatic and requested zero pose. Returns EV_ZERO_POSE or 0."""
    events = 0
    dt_nominal = 0.01
    if still:
        if st[A_CUR_N] == 0.0:
            st[A_CUR_T0] = t
            zq[CUR1, :] = 0.0
            zq[CUR2, :] = 0.0
            zq[CUR1, 0] = 1e-9  # reference for sign alignment
            zq[CUR2, 0] = 1e-9
        _accumulate(zq, CUR1, q1)
        _accumulate(zq, CUR2, q2)
        st[A_CUR_N] += 1.0
    else:
        if st[A_CUR_N] > 0.0 and t - st[A_CUR_T0] >= 0.3:
            zq[LAST1, :] = zq[CUR1, :]
            zq[LAST2, :] = zq[CUR2, :]
            st[A_LAST_N] = st[A_CUR_N]
            st[A_LAST_END] = t
        st[A_CUR_N] = 0.0
        st[A_AUTO_ACTIVE] = 0.0
    cur_dur = t - st[A_CUR_T0] + dt_nominal if st[A_CUR_N] > 0.0 else 0.0

    if st[A_ZERO_KIND] == 0.0:  # until told otherwise, the first pose is zero
        zq[ZQ1, :] = q1
        zq[ZQ2, :] = q2
        st[A_ZERO_KIND] = 1.0
        events |= EV_ZERO_POSE
    if st[A_ZERO_REQ] != 0.0:
        if st[A_ZERO_REQ] == 1.0:  # requested, not yet applied (see apply_zero_request)
            select_zero(st, zq, q1, q2, cur_dur)
        st[A_ZERO_REQ] = 0.0
        events |= EV_ZERO_POSE
        # the clinician's zero is the straight leg: f was decided on excursions from the old zero
        # (a seated pose the automatic zero took for standing reads the extensions as flexion, and
        # the locked f kept them negative after this request). Decide it again from this one. (Not
        # for the automatic zero: a lock from motion before it was decided from the first sample,
        # usually the better guess of standing.)
        st[A_FLEX_LOCKED] = 0.0
    elif cfg[K_ZP_AUTO] != 0.0 and st[A_ZERO_KIND] <= 2.0 and st[A_CUR_N] > 0.0:
        # "at the start" counts from the first sample (A_T), not from the clock's origin: a recording
        # stamped with the device's uptime or the Unix time starts far from t = 0
        started_early = st[A_T] - (t - st[A_CUR_T0]) <= cfg[K_ZP_AUTO_WITHIN]
        if st[A_ZERO_KIND] == 1.0 and started_early and cur_dur >= cfg[K_ZP_WINDOW]:
            st[A_ZERO_KIND] = 2.0
            st[A_AUTO_ACTIVE] = 1.0
            events |= EV_ZERO_POSE
        if st[A_AUTO_ACTIVE] != 0.0:
            _set_zero(zq, CUR1, CUR2)
    if events:
        st[A_ALPHA_INIT] = 0.0
        st[A_FLEX_FROZEN] = 0.0
        st[A_FLEX_POS] = 0.0
        st[A_FLEX_NEG] = 0.0
        st[A_LOCK_POS] = 0.0
        st[A_LOCK_NEG] = 0.0
        st[A_ANCHOR] = 0.0
        st[A_ANCHOR_PENDING] = 0.0
    return events
