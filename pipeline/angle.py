"""Knee flexion angle from the axis and the two orientations (thesis 3.6, eq. 3.9), online.

Per sample, with Rₙ = q_earth_sensorₙ as matrices and the current axis estimate j1, j2:

1. **Relative heading from the hinge** (cf. Laidig, Schauer & Seel 2017): without a magnetometer, or
   in a disturbed field, the two sensors' headings drift apart. R1 j1 and R2 j2 must point the same
   way in the horizontal plane, so δ = heading(R1 j1) − heading(R2 j2) is low-passed on the *doubled*
   angle (sign-free, weighted by how horizontal the axis is); R2 is replaced by Rz(δ) R2.
2. **Branch**: δ is known modulo π. The branch (δ or δ + π) is the one under which the relative angular
   rate is parallel to the axis (the current axis once converged, each branch's best line before),
   re-scored every 0.25 s of motion over a 10 s window and switched only on decisive evidence; with
   a magnetometer δ ≈ 0 is the prior; where the gyros cannot tell (planar motion about a horizontal
   axis), the accelerometers' joint-centre fit decides (``pipeline.joint_center``; with a
   magnetometer, where it is decisive against that prior), and an
   impossible angle (> 170°) on an undecided branch switches it. j2's sign s then follows from the
   3-D agreement of R1 j1 and Rz(δ) R2 j2.
3. **Eq. 3.9**: α_m = signed angle between R1(j1 × c) and Rz(δ)R2(s j2 × c) about the joint axis;
   α = f·(α_m − α_m(zero pose)). The zero-pose term is re-evaluated with the current axis, so a
   refined axis never leaves a stale bias. f = ±1 makes flexion positive (the knee flexes much
   further than it hyper-extends from the zero pose).
4. **Gyro fusion** (CMR with gyro integration, thesis 2.3.2): α̇ = f·(s j2·g2 − j1·g1), integrated
   and pulled towards the eq.-3.9 angle with time constant τ (complementary filter).

The zero pose (a pose of known angle, standing straight = 0°) is set explicitly (a request averaged
over the current or last still window) or automatically from the first still period at the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.joint_center import N_JCOL, joint_row, score_joint_branches
from pipeline.timebase import MAX_GAP_S

FloatArray = NDArray[np.float64]

# --- configuration indices ---
K_HEADING_TAU = 0
K_HEADING_TAU_MIN = 1
K_BRANCH_SEP = 2
K_BRANCH_RATIO = 3
K_FUSION_TAU = 4
K_STILL_GYR = 5
K_STILL_ACC = 6
K_ZP_WINDOW = 7
K_ZP_AUTO = 8
K_ZP_AUTO_WITHIN = 9
K_FLEX_LOCK = 10
K_MAX_DT = 11
K_FUSION_TAU_UNCONV = 12
K_CONV_HINT = 13  # rad, the axis filter's convergence spread
K_MAX_PLAUSIBLE = 14
K_IMPLAUSIBLE_HOLD = 15
K_JOINT_RATIO = 16
K_JOINT_SEP = 17
K_JOINT_TAU = 18
K_JOINT_T = 19
K_JOINT_WEAK = 20
K_JOINT_LEVER = 21
N_KCFG = 22

# --- state indices ---
A_T = 0  # s since the first sample
A_HC_C = 1  # low-passed weighted cos 2δ
A_HC_S = 2  # low-passed weighted sin 2δ
A_DELTA = 3  # rad, δ (known mod π), unwrapped to stay continuous
A_BRANCH = 4  # 0 or 1 (δ + branch·π)
A_E0 = 5  # branch residual EMAs
A_E1 = 6
A_SIGN = 7  # s, ±1
A_ALPHA = 8  # fused output angle, rad
A_ALPHA_INIT = 9
A_FLEX = 10  # f, ±1
A_FLEX_POS = 11  # largest positive / negative excursion of α_m − α_m0 (rad)
A_FLEX_NEG = 12
A_FLEX_LOCKED = 13
A_ZERO_KIND = 14  # 0 none, 1 first sample, 2 automatic, 3 explicit
A_ZERO_REQ = 15  # 1: set the zero pose at the next sample
A_CUR_N = 16  # samples in the current still window
A_CUR_T0 = 17
A_LAST_N = 18
A_AUTO_ACTIVE = 19  # auto zero pose follows the current still window
A_BIAS = 20  # reported zero-pose bias, deg
A_STILL = 21
A_PREV_T = 22
A_DELTA_FULL = 23  # δ + branch·π, rad
A_T_CONV = 24  # s since the axis converged (0 while not converged)
A_MAG_T = 25  # time of the last sample with both magnetometers (-inf: none)
A_ANCHOR = 26  # rad added to the angle to keep it continuous over an axis re-initialisation
A_ANCHOR_PENDING = 27  # 1: re-anchor at the next convergence
A_BLOCK_T0 = 28  # start of the current 1 s block of the minimum-flexion ring
A_RING_POS = 29
A_PRE_MIN = 30  # minimum flexion in the ~10 s before an axis re-initialisation (rad; inf: unknown)
A_WIN_LEFT = 31  # s left in the window that re-anchors the minimum after re-convergence
A_WIN_MIN = 32
A_RING = 33  # 12 slots: minimum output angle (rad) of each of the last 1 s blocks (converged samples)
N_RING = 12
RING_SKIP = 3  # blocks before a re-initialisation left out: a slip corrupts the angle before it is seen
A_LOCK_POS = A_RING + N_RING  # excursions seen with a tight axis cloud: only these may lock f
A_LOCK_NEG = A_LOCK_POS + 1
A_LAST_END = A_LOCK_NEG + 1  # when the last completed still window ended (s)
A_LOCK_J1 = A_LAST_END + 1  # 3 slots each: j1 and s·j2 when f was locked (sensor frames)
A_LOCK_J2 = A_LOCK_J1 + 3
A_EV_N = A_LOCK_J2 + 3  # filled rows of the branch-evidence window
A_EV_POS = A_EV_N + 1
A_EV_MT = A_EV_POS + 1  # s of motion seen by the branch check
A_EV_LAST = A_EV_MT + 1  # motion time of the newest window row
A_EV_EVAL = A_EV_LAST + 1  # motion time of the last evaluation
A_EV_RATE = A_EV_EVAL + 1  # mean ‖u1‖² + ‖u2‖² over the window (rad²/s²)
A_IMPLAUSIBLE_T = A_EV_RATE + 1  # s the converged angle has been beyond K_MAX_PLAUSIBLE
A_PRE_J1 = A_IMPLAUSIBLE_T + 1  # 3 slots each: j1 and s·j2 just before an axis re-initialisation
A_PRE_J2 = A_PRE_J1 + 3
A_SNAP = A_PRE_J2 + 3  # N_RING × 6 slots: j1, s·j2 at the start of each 1 s block (converged)
A_FLEX_FROZEN = A_SNAP + 6 * N_RING  # 1 from a re-initialisation to the next zero pose: f is kept
A_PG = A_FLEX_FROZEN + 1  # 6 slots: previous g1, g2 (rad/s)
A_GD = A_PG + 6  # 6 slots: ġ1, ġ2 (rad/s², backward differences; low-passed with the joint rows)
A_EA0 = A_GD + 6  # joint-centre residuals of the two branches (m²/s⁴), see pipeline.joint_center
A_EA1 = A_EA0 + 1
A_EA_T = A_EA1 + 1  # t statistic of their difference (> 0 favours branch 0)
A_JF_ON = A_EA_T + 1  # 1 once the joint-row low-pass below holds a value
A_JF = A_JF_ON + 1  # 2 × N_JCOL slots: the two stages of the joint-row low-pass
A_WIN_WAIT = A_JF + 2 * N_JCOL  # s (converged) since the window after a slip opened
A_WIN_U = A_WIN_WAIT + 1  # the output unwrapped over the window (rad) ...
A_WIN_PREV = A_WIN_U + 1  # ... and the output it was unwrapped from last
A_CK1 = A_WIN_PREV + 1  # 1 + the basis axis eq. 3.9's c was built from last sample, sensor 1 (0: none)
A_CK2 = A_CK1 + 1  # ... sensor 2
A_WIN_DELTA = A_CK2 + 1  # δ + branch·π (rad) when the window after a slip (re)started
A_F_PRE = A_WIN_DELTA + 1  # f before the slip, with the axes of A_PRE_J1 (see angle_step)
N_ASTATE = A_F_PRE + 1
EV_JOINT = 10  # first joint-evidence column of the window rows
SAME_AXIS_COS = math.cos(math.radians(30.0))  # an axis that did not slip is back within this

# branch-evidence window (N_EV, 34): one row per EV_SPACING_S of motion: u1 = R1 g1, u2 = R2 g2 (rad/s,
# each sensor's own earth frame) and q1 (wxyz). It is re-scored with the *current* axis and δ, so
# evidence gathered while the axis was still wrong never outvotes what the converged axis says.
# Columns EV_JOINT: hold the accelerometer evidence of pipeline.joint_center (joint_row).
N_EV = 512
EV_SPACING_S = 0.02
EV_EVERY_S = 0.25  # motion time between re-scorings
EV_MIN_ROWS = 25
#: without magnetometers the branch is a coin toss at the first movement, and the wrong one reads
#: the first flexion mirrored: while the window holds fewer than EV_EARLY_ROWS rows (2 s of motion)
#: it is scored from EV_MIN_ROWS_EARLY rows (0.24 s) and every EV_EVERY_EARLY_S. The decisive tests
#: stay as they are. (With magnetometers their north picks the branch from the start: no change.)
EV_MIN_ROWS_EARLY = 12
EV_EVERY_EARLY_S = 0.1
EV_EARLY_ROWS = 100

# the axis is "roughly known" (branch evidence trusted) once its cloud is within this many
# convergence spreads (20°; 3 until session 17: in the first squat without magnetometers the
# accelerometers decided 0.2 s before the cloud was within 15°, BENCHMARKS.md)
AXIS_OK_FACTOR = 4.0
#: s of settled axis after re-convergence whose minimum output re-anchors the zero after a slip
WIN_S = 4.0
#: s after re-convergence from which the window takes the axis as it is, settled or not (a knee
#: whose cloud stays wide must get its zero back too)
WIN_MAX_WAIT_S = 15.0
#: ... and it starts again while δ moves more than this (rad) within it: a heading that still
#: relaxes onto the new axis moves the angle's offset with it (9D walk seed 19: δ settling over 8 s
#: after re-convergence, the zero came back 6.3° off)
WIN_DELTA_TOL = math.radians(1.0)
FLEX_RELOCK_COS = math.cos(math.radians(20.0))  # the locked f belongs to the axis lines it was decided on

# quaternion rows in the (6, 4) array `zq`
ZQ1 = 0  # zero pose q1, q2
ZQ2 = 1
CUR1 = 2  # sums over the current still window
CUR2 = 3
LAST1 = 4  # sums over the last completed still window
LAST2 = 5

EV_ZERO_POSE = 16
EV_BRANCH = 32


@dataclass(frozen=True, slots=True)
class AngleParams:
    """Angle stage tuning; times in s, rates rad/s, acc m/s², angles deg."""

    heading_tau_s: float = 2.0
    heading_tau_min_s: float = 0.3  # fast start: τ grows from this to heading_tau_s
    branch_switch_ratio: float = 0.6  # switch when the other branch's residual is below this share ...
    # ... and below the current one by this share of the mean squared rate (sin² of ~6° between the
    # relative rate and the axis): in planar motion about a horizontal axis both branches fit alike
    # and their residuals differ only by noise and axis error
    branch_min_separation: float = 0.01
    fusion_tau_s: float = 0.3
    # while the axis is uncertain the gyro rate along it is as wrong as eq. 3.9: follow eq. 3.9 at
    # about the same pace, so the output catches up as soon as the axis is found
    fusion_tau_unconverged_s: float = 0.3
    still_gyro_rad_s: float = 0.15
    still_acc_m_s2: float = 0.6  # | ‖acc‖ − g | below this for both sensors
    zero_pose_window_s: float = 1.0
    auto_zero_pose: bool = True
    auto_zero_pose_within_s: float = 5.0
    flexion_lock_deg: float = 30.0
    # the longest step the heading and angle stages take (s): every interval up to a gap, so that one
    # that lost samples is integrated whole, as the orientation filters integrate it (capped at
    # 0.05 s, 3 lost samples of fast motion on the real hinge read 32° low for 0.2 s; BENCHMARKS.md)
    max_dt_s: float = MAX_GAP_S
    # planar motion about a horizontal axis without a magnetometer (seated extensions) leaves the
    # heading branch undecided by the gyros; the wrong branch reads ~180° − α for a thigh held
    # horizontal. An angle beyond this for implausible_hold_s, with the branch undecided, switches it.
    max_plausible_deg: float = 170.0
    # without a magnetometer, when the gyros cannot tell the branches apart, the accelerometers'
    # joint-centre fit decides (pipeline.joint_center): the other branch's mean squared residual
    # must be below this share of the current one's and lower by at least this much (m²/s⁴)
    joint_switch_ratio: float = 0.5
    joint_min_separation_m2_s4: float = 0.01
    # ... or, when the two residuals share a large soft-tissue part, the other branch is lower by at
    # least this share with a t statistic (over blocks of the window) above joint_t_min. The same
    # share vetoes a gyro-evidence switch the accelerometers contradict.
    joint_weak_ratio: float = 0.85
    joint_t_min: float = 4.0
    # every joint-evidence column is low-passed alike (two first-order stages, ≈2 Hz): the equation
    # is linear in the columns, so it still holds, while skin vibration, impacts and the noise of the
    # differentiated rate go (the knee's own acceleration is slower)
    joint_lowpass_tau_s: float = 0.05
    # the joint centre lies within this distance of the sensors (m, root-sum-square of both lever
    # arms): a branch that needs the knee metres away does not describe a leg (pipeline.joint_center)
    joint_max_lever_m: float = 1.0
    implausible_hold_s: float = 0.5

    def to_array(self) -> FloatArray:
        c = np.zeros(N_KCFG)
        c[K_HEADING_TAU] = self.heading_tau_s
        c[K_HEADING_TAU_MIN] = self.heading_tau_min_s
        c[K_BRANCH_RATIO] = self.branch_switch_ratio
        c[K_BRANCH_SEP] = self.branch_min_separation
        c[K_FUSION_TAU] = self.fusion_tau_s
        c[K_STILL_GYR] = self.still_gyro_rad_s
        c[K_STILL_ACC] = self.still_acc_m_s2
        c[K_ZP_WINDOW] = self.zero_pose_window_s
        c[K_ZP_AUTO] = 1.0 if self.auto_zero_pose else 0.0
        c[K_ZP_AUTO_WITHIN] = self.auto_zero_pose_within_s
        c[K_FLEX_LOCK] = math.radians(self.flexion_lock_deg)
        c[K_MAX_DT] = self.max_dt_s
        c[K_MAX_PLAUSIBLE] = math.radians(self.max_plausible_deg)
        c[K_IMPLAUSIBLE_HOLD] = self.implausible_hold_s
        c[K_JOINT_RATIO] = self.joint_switch_ratio
        c[K_JOINT_SEP] = self.joint_min_separation_m2_s4
        c[K_JOINT_TAU] = self.joint_lowpass_tau_s
        c[K_JOINT_T] = self.joint_t_min
        c[K_JOINT_WEAK] = self.joint_weak_ratio
        c[K_JOINT_LEVER] = self.joint_max_lever_m
        c[K_FUSION_TAU_UNCONV] = self.fusion_tau_unconverged_s
        c[K_CONV_HINT] = math.radians(5.0)
        return c


def new_angle_state() -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fresh (scalar state (N_ASTATE,), quaternion rows (6, 4), branch-evidence window (N_EV, 34))."""
    st = np.zeros(N_ASTATE)
    st[A_SIGN] = 1.0
    st[A_FLEX] = 1.0
    st[A_PREV_T] = math.nan
    st[A_MAG_T] = -math.inf
    st[A_PRE_MIN] = st[A_WIN_MIN] = math.inf
    st[A_RING : A_RING + N_RING] = math.inf
    zq = np.zeros((6, 4))
    zq[ZQ1, 0] = zq[ZQ2, 0] = 1.0
    return st, zq, np.zeros((N_EV, EV_JOINT + N_JCOL))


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
def _matvec(r: FloatArray, v: FloatArray, out: FloatArray) -> None:
    for i in range(3):
        out[i] = r[i, 0] * v[0] + r[i, 1] * v[1] + r[i, 2] * v[2]


@nb.njit(cache=True)
def _rotz(angle: float, v: FloatArray, out: FloatArray) -> None:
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
    _matvec(r1, tmp, v1)
    tmp[0] = j2s[1] * c2[2] - j2s[2] * c2[1]
    tmp[1] = j2s[2] * c2[0] - j2s[0] * c2[2]
    tmp[2] = j2s[0] * c2[1] - j2s[1] * c2[0]
    _matvec(r2c, tmp, v2)
    _matvec(r1, j1, a)
    _matvec(r2c, j2s, tmp)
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


#: the zero pose's own hinge heading needs both views of the axis this far from vertical (the
#: horizontal part of the unit axis, ≈ sin 17°); nearer vertical, today's δ stands in
ZERO_HEADING_MIN_H = 0.3
#: ... and an axis converged this long (s): a just-converged axis can still be 10-20° off, and
#: switching between the two headings as convergence came and went made a 12-s squat recording
#: (9D, soft tissue, seed 2) read up to 50° off for half a second (RMSE 0.7 → 4.3°)
ZERO_HEADING_AFTER_S = 3.0


@nb.njit(cache=True)
def _zero_heading_own(st: FloatArray) -> bool:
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
    _matvec(r0, j1, h1)
    _matvec(q2, j2s, h2)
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


@nb.njit(cache=True)
def is_still(cfg: FloatArray, g1: FloatArray, g2: FloatArray, a1: FloatArray, a2: FloatArray) -> bool:
    """Both sensors still: small rates and specific force close to gravity."""
    lim = cfg[K_STILL_GYR]
    if g1[0] ** 2 + g1[1] ** 2 + g1[2] ** 2 > lim * lim or g2[0] ** 2 + g2[1] ** 2 + g2[2] ** 2 > lim * lim:
        return False
    n1 = math.sqrt(a1[0] ** 2 + a1[1] ** 2 + a1[2] ** 2)
    n2 = math.sqrt(a2[0] ** 2 + a2[1] ** 2 + a2[2] ** 2)
    return bool(abs(n1 - 9.81) < cfg[K_STILL_ACC] and abs(n2 - 9.81) < cfg[K_STILL_ACC])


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
    alpha_0 = zero_pose_angle(zq, rz, j1, j2s, np.empty((6, 3)), _zero_heading_own(st))
    st[A_BIAS] = -math.degrees(st[A_FLEX] * alpha_0)
    return float(st[A_BIAS])


@nb.njit(cache=True)
def note_gap(st: FloatArray) -> None:
    """The data had a gap and the orientation filters restarted from the next sample: their headings
    (and so δ) start afresh. Re-estimate the heading quickly and re-sync the angle to eq. 3.9."""
    st[A_HC_C] = 0.0
    st[A_HC_S] = 0.0
    st[A_E0] = 0.0
    st[A_E1] = 0.0
    st[A_EV_N] = 0.0  # the window's rows are in the old headings' frames
    st[A_EV_POS] = 0.0
    st[A_T_CONV] = 0.0
    st[A_ALPHA_INIT] = 0.0
    st[A_JF_ON] = 0.0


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


@nb.njit(cache=True)
def _store_axes(st: FloatArray, base: int, j1: FloatArray, j2s: FloatArray) -> None:
    """st[base : base + 6] := j1, s·j2 (the layout of A_LOCK_J1, A_PRE_J1 and the A_SNAP slots)."""
    for k in range(3):
        st[base + k] = j1[k]
        st[base + 3 + k] = j2s[k]


@nb.njit(cache=True)
def _axes_agreement(st: FloatArray, base: int, j1: FloatArray, j2s: FloatArray) -> tuple[float, float]:
    """Cosines between (j1, s·j2) and the pair stored at st[base : base + 6] (0 for a zero pair)."""
    c1 = j1[0] * st[base] + j1[1] * st[base + 1] + j1[2] * st[base + 2]
    c2 = j2s[0] * st[base + 3] + j2s[1] * st[base + 4] + j2s[2] * st[base + 5]
    return c1, c2


@nb.njit(cache=True)
def _open_window(st: FloatArray) -> None:
    """(Re)open the window that re-anchors the zero after a slip: WIN_S of settled motion from now,
    its minimum and its waiting time from scratch, δ's drift measured from today's."""
    st[A_WIN_LEFT] = WIN_S
    st[A_WIN_MIN] = math.inf
    st[A_WIN_WAIT] = 0.0
    st[A_WIN_DELTA] = st[A_DELTA_FULL]


@nb.njit(cache=True)
def _restart_flexion_sign(st: FloatArray) -> None:
    """The angle's geometry changed (branch or j2 sign): decide f again from new excursions.

    Not after a re-initialisation (until the next zero pose): the excursions would be measured
    against a zero pose of the old mounting; f is carried over the slip instead (see angle_step).
    There the anchor that carries the zero belongs to the old geometry: the window that re-anchors
    it opens again (6D walk seed 8: re-anchored on the wrong branch, which the gyros refuted 3 s
    later, and the zero stayed 69° off).
    """
    if st[A_FLEX_FROZEN] != 0.0:
        if st[A_ANCHOR_PENDING] == 0.0 and math.isfinite(st[A_PRE_MIN]):
            _open_window(st)
        return
    st[A_FLEX_LOCKED] = 0.0
    st[A_FLEX_POS] = 0.0
    st[A_FLEX_NEG] = 0.0
    st[A_LOCK_POS] = 0.0
    st[A_LOCK_NEG] = 0.0


@nb.njit(cache=True)
def score_branches(
    st: FloatArray, ev: FloatArray, j1: FloatArray, delta: float, work: FloatArray, own_line: bool
) -> None:
    """st[A_E0 + b] := mean over the evidence window of the relative rate's squared distance from
    the axis line in sensor 1's frame, v = R1ᵀ(u1 − Rz(δ + bπ) u2) (rad²/s²).

    Under the right branch the relative angular rate stays on the knee axis (a hinge); under the
    wrong one it does not, unless the axis is horizontal and the motion planar (then both score
    alike). The line is today's axis j1, or with ``own_line`` each branch's own best line (trace −
    λ_max of Σ v vᵀ): before the cloud has converged its axis can be 10-15° off, and the residual
    of such an axis differs between the branches by the thigh's own rate (in a squat the wrong
    branch's relative rate, nearly the segments' rates cancelling, is small), which picked the
    wrong branch; each branch fitted alike is the fair comparison then.
    """
    r = np.empty((3, 3))
    u2b, tmp, v = work[3], work[4], work[5]
    n = int(st[A_EV_N])
    sr = 0.0
    scat = np.zeros((2, 3, 3))
    for i in range(n):
        for k in range(6):
            sr += ev[i, k] * ev[i, k]
        quat_to_matrix(ev[i, 6:10], r)
        for b in range(2):
            _rotz(delta + b * math.pi, ev[i, 3:6], u2b)
            for k in range(3):
                tmp[k] = ev[i, k] - u2b[k]
            for k in range(3):
                v[k] = r[0, k] * tmp[0] + r[1, k] * tmp[1] + r[2, k] * tmp[2]
            for a in range(3):
                for c in range(3):
                    scat[b, a, c] += v[a] * v[c]
    for b in range(2):
        if own_line:
            lam = np.linalg.eigvalsh(scat[b])
            e = lam[0] + lam[1]
        else:
            # Σ ‖v × j1‖² = tr S − j1ᵀ S j1 (j1 unit)
            e = scat[b, 0, 0] + scat[b, 1, 1] + scat[b, 2, 2]
            for a in range(3):
                for c in range(3):
                    e -= j1[a] * scat[b, a, c] * j1[c]
        st[A_E0 + b] = max(e, 0.0) / n
    st[A_EV_RATE] = sr / n


@nb.njit(cache=True)
def _decisive(cfg: FloatArray, st: FloatArray, better: int, strict: bool) -> bool:
    """Does the window clearly favour branch ``better`` over the other one?

    ``strict`` (to overrule the magnetometer): a three times smaller ratio and larger separation;
    an axis a few degrees off in squats already tips the plain test, a heading error of > 90° that
    only this can reveal is rare.
    """
    e_b = st[A_E0 + better]
    e_o = st[A_E0 + 1 - better]
    k = 3.0 if strict else 1.0
    return bool(e_b * k < cfg[K_BRANCH_RATIO] * e_o and e_o - e_b > k * cfg[K_BRANCH_SEP] * st[A_EV_RATE])


@nb.njit(cache=True)
def _joint_favours(cfg: FloatArray, st: FloatArray, better: int) -> bool:
    """Do the accelerometers lean towards ``better`` (residual below the weak share of the other's)?"""
    return bool(st[A_EA0 + better] < cfg[K_JOINT_WEAK] * st[A_EA0 + 1 - better])


@nb.njit(cache=True)
def _joint_decisive(cfg: FloatArray, st: FloatArray, better: int) -> bool:
    """Do the accelerometers (joint-centre fit, pipeline.joint_center) clearly favour ``better``?

    Either by a large ratio, or by a smaller one held consistently over the window (t statistic):
    soft tissue adds the same large residual to both branches and hides the ratio.
    """
    e_b = st[A_EA0 + better]
    e_o = st[A_EA0 + 1 - better]
    t = st[A_EA_T] if better == 0 else -st[A_EA_T]
    if e_o - e_b <= cfg[K_JOINT_SEP]:
        return False
    return bool(e_b < cfg[K_JOINT_RATIO] * e_o or (t > cfg[K_JOINT_T] and e_b < cfg[K_JOINT_WEAK] * e_o))


#: product of the horizontal lengths of R1 j1 and R2 j2 (1: both axes horizontal) from which the
#: hinge heading low-pass runs at its full rate at rest; below it, proportionally slower
HEADING_FULL_WEIGHT = 0.25


@nb.njit(cache=True)
def heading_and_branch(
    cfg: FloatArray, st: FloatArray, r1: FloatArray, r2: FloatArray, j1: FloatArray, j2: FloatArray,
    g1: FloatArray, g2: FloatArray, dt: float, moving: bool, converged: bool, mag_recent: bool,
    work: FloatArray, q1: FloatArray, ev: FloatArray, axis_ok: bool, a1: FloatArray, a2: FloatArray,
    jrow: FloatArray, psi_fit: float, psi_early: float,
) -> int:  # fmt: skip
    """Update the hinge-based relative heading δ and its branch. Returns EV_BRANCH on a switch.

    ``jrow`` (N_JCOL,) is scratch for this sample's joint-centre row. ``psi_fit`` (rad, NaN if none)
    is the axis stage's relative-orientation fit of the same heading, branch included, where it is
    decisive (``pipeline.axis.relative.fit_relative``): it then picks the branch nearer to it, since
    it weighs all data so far and not the samples of today's axis. ``psi_early`` (rad, NaN if none) is
    the same fit on less motion than that needs: it switches the branch only where the
    accelerometers lean the same way and the gyros do not decisively keep the current one (the
    first squat of a short recording; alone, an early fit of walking took the rigid-body mode).

    The branch is re-scored every EV_EVERY_S of motion over the evidence window (``ev``, see N_EV)
    with today's axis and δ; without magnetometers sooner and more often while the window is young
    (EV_MIN_ROWS_EARLY).

    Both low-passes run fast while the axis is not converged (old δ from a wrong axis is worthless)
    and slow down to their full time constants over the seconds after convergence.
    """
    st[A_T_CONV] = st[A_T_CONV] + dt if converged else 0.0
    h1, h2, u1, u2 = work[0], work[1], work[2], work[3]
    _matvec(r1, j1, h1)
    _matvec(r2, j2, h2)
    n1 = math.hypot(h1[0], h1[1])
    n2 = math.hypot(h2[0], h2[1])
    wgt = n1 * n2
    if wgt > 1e-6:
        d2 = 2.0 * (math.atan2(h1[1], h1[0]) - math.atan2(h2[1], h2[0]))
        tau = min(cfg[K_HEADING_TAU], cfg[K_HEADING_TAU_MIN] + 0.5 * st[A_T_CONV])
        a = min(1.0, dt / tau)
        if not moving:
            # at rest, a time-based window fills with samples that all say the same; with the axis
            # near the vertical they say nothing about δ (a rig on its side, held still: dfjimu trial 5,
            # t = 169-182 s, δ wandered 14° and the angle with it). Then hold δ; in motion it must follow
            # the axis quickly (start-up, a slip)
            a *= min(1.0, wgt / HEADING_FULL_WEIGHT)
        st[A_HC_C] += a * (wgt * math.cos(d2) - st[A_HC_C])
        st[A_HC_S] += a * (wgt * math.sin(d2) - st[A_HC_S])
        # δ is only known modulo π; keep it continuous (unwrapped) so crossing ±90° never flips the
        # branch, and with it j2's sign, by itself
        principal = 0.5 * math.atan2(st[A_HC_S], st[A_HC_C])
        step = (principal - st[A_DELTA] + 0.5 * math.pi) % math.pi - 0.5 * math.pi
        st[A_DELTA] += step
    # rate derivatives for the joint-centre evidence (backward differences, low-passed below); none
    # across a gap (the low-pass restarts there, A_JF_ON = 0): the last rate before it is stale
    fresh = st[A_JF_ON] == 0.0
    for k in range(3):
        st[A_GD + k] = (g1[k] - st[A_PG + k]) / dt if dt > 0.0 and not fresh else 0.0
        st[A_GD + 3 + k] = (g2[k] - st[A_PG + 3 + k]) / dt if dt > 0.0 and not fresh else 0.0
    for k in range(3):
        st[A_PG + k] = g1[k]
        st[A_PG + 3 + k] = g2[k]
    joint_row(r1, r2, a1, a2, g1, g2, st[A_GD : A_GD + 3], st[A_GD + 3 : A_GD + 6], jrow)
    if st[A_JF_ON] == 0.0:
        st[A_JF_ON] = 1.0
        for k in range(N_JCOL):
            st[A_JF + k] = st[A_JF + N_JCOL + k] = jrow[k]
    else:
        a_jf = min(1.0, dt / max(cfg[K_JOINT_TAU], 1e-9))
        for k in range(N_JCOL):
            st[A_JF + k] += a_jf * (jrow[k] - st[A_JF + k])
            st[A_JF + N_JCOL + k] += a_jf * (st[A_JF + k] - st[A_JF + N_JCOL + k])
    events = 0
    if moving:
        st[A_EV_MT] += dt
        if st[A_EV_MT] - st[A_EV_LAST] >= EV_SPACING_S:
            st[A_EV_LAST] = st[A_EV_MT]
            pos = int(st[A_EV_POS])
            _matvec(r1, g1, u1)
            _matvec(r2, g2, u2)
            for k in range(3):
                ev[pos, k] = u1[k]
                ev[pos, 3 + k] = u2[k]
            for k in range(4):
                ev[pos, 6 + k] = q1[k]
            for k in range(N_JCOL):
                ev[pos, EV_JOINT + k] = st[A_JF + N_JCOL + k]
            st[A_EV_POS] = (pos + 1) % N_EV
            st[A_EV_N] = min(st[A_EV_N] + 1.0, N_EV)
        young = not mag_recent and st[A_EV_N] < EV_EARLY_ROWS
        every = EV_EVERY_EARLY_S if young else EV_EVERY_S
        if st[A_EV_MT] - st[A_EV_EVAL] >= every and st[A_EV_N] >= (
            EV_MIN_ROWS_EARLY if young else EV_MIN_ROWS
        ):
            st[A_EV_EVAL] = st[A_EV_MT]
            score_branches(st, ev, j1, st[A_DELTA], work, not converged)
            score_joint_branches(
                ev[:, EV_JOINT:], int(st[A_EV_N]), st[A_DELTA], cfg[K_JOINT_LEVER], st[A_EA0 : A_EA0 + 3]
            )
            cur = int(st[A_BRANCH])
            other = 1 - cur
            # the scores are only as good as the axis they use: the gyro evidence decides only on a
            # roughly known axis (``axis_ok``) without a magnetometer, a converged one to overrule
            # the magnetometer's prior
            trusted = converged if mag_recent else axis_ok
            # an early fit against the current branch that the accelerometers lean to, the gyros not
            # decisively against it ...
            early = (
                psi_early == psi_early
                and abs(wrap_pi(st[A_DELTA] + cur * math.pi - psi_early)) > 0.5 * math.pi
                and _joint_favours(cfg, st, other)
                and not (trusted and _decisive(cfg, st, cur, False))
            )
            # ... or decisive gyros the accelerometers do not clearly contradict (in near-planar
            # motion the gyro residuals differ by axis error and soft tissue only, the knee's
            # acceleration does not)
            gyros = trusted and _decisive(cfg, st, other, mag_recent) and not _joint_favours(cfg, st, cur)
            # ... and where the gyros do not keep the current branch, the knee's acceleration as seen
            # from both sensors (planar motion about a horizontal axis: the gyros cannot tell). The
            # joint-centre fit uses δ, not the axis: a roughly known axis will do
            accel = (
                axis_ok
                and not (trusted and _decisive(cfg, st, cur, False))
                and _joint_decisive(cfg, st, other)
            )
            if psi_fit == psi_fit:
                # ... unless the gyros decisively keep the current branch on a trusted axis: then the
                # fit is what is wrong (9D walk seed 15: after a slip it settled 207° off the true
                # heading of 0.4°, flip ratio 16-18, against a gyro window 1500 times in favour of
                # the current branch; it switched, and the walk read 52° off from then on)
                kept = trusted and _decisive(cfg, st, cur, False)
                if abs(wrap_pi(st[A_DELTA] + cur * math.pi - psi_fit)) > 0.5 * math.pi and not kept:
                    st[A_BRANCH] = float(other)
                    _restart_flexion_sign(st)
                    events |= EV_BRANCH
            elif early or gyros:
                st[A_BRANCH] = float(other)
                _restart_flexion_sign(st)
                events |= EV_BRANCH
            elif mag_recent:
                # both sensors see the magnetic field: their headings already agree, δ ≈ 0 is the
                # natural branch; only decisive gyro evidence (a disturbed field) overrides it
                preferred = 0 if abs(wrap_pi(st[A_DELTA])) <= 0.5 * math.pi else 1
                # ... and so do the accelerometers (a seated extension with one sensor's north turned
                # from the first sample: neither the gyros nor the relative-orientation fit can
                # refute it there, the knee's acceleration can)
                kept = (trusted and _decisive(cfg, st, cur, True)) or (
                    axis_ok and _joint_decisive(cfg, st, cur)
                )
                if preferred != cur and not kept:
                    st[A_BRANCH] = float(preferred)
                    _restart_flexion_sign(st)
                    events |= EV_BRANCH
                elif preferred == cur and accel:
                    st[A_BRANCH] = float(other)
                    _restart_flexion_sign(st)
                    events |= EV_BRANCH
            elif accel:
                st[A_BRANCH] = float(other)
                _restart_flexion_sign(st)
                events |= EV_BRANCH
    st[A_DELTA_FULL] = st[A_DELTA] + st[A_BRANCH] * math.pi
    return events


@nb.njit(cache=True)
def angle_step(
    cfg: FloatArray, st: FloatArray, zq: FloatArray, r1: FloatArray, r2: FloatArray,
    j1: FloatArray, j2: FloatArray, g1: FloatArray, g2: FloatArray, dt: float, converged: bool,
    spread_rad: float, r2c: FloatArray, rz: FloatArray, work: FloatArray, j2s: FloatArray,
    delta_prev: float,
) -> int:  # fmt: skip
    """Eq. 3.9 + zero pose + flexion sign + gyro fusion; writes st[A_ALPHA] (rad) and st[A_BIAS] (deg).

    ``rz`` (3, 3) holds Rz(st[A_DELTA_FULL]), built by the caller after ``heading_and_branch`` (the
    kernel uses the same matrix for the axis step); ``r2c`` (3, 3) is scratch for Rz(δ) R2.
    ``delta_prev`` (rad) is st[A_DELTA_FULL] before this sample's ``heading_and_branch``: the change of
    eq. 3.9 that δ's own update makes is not a knee motion, and the fused output takes it at once.
    """
    events = 0
    r2c[:, :] = rz @ r2
    # j2's sign from the 3-D agreement of the two earth axes
    h1, h2 = work[0], work[1]
    _matvec(r1, j1, h1)
    _matvec(r2c, j2, h2)
    dot = h1[0] * h2[0] + h1[1] * h2[1] + h1[2] * h2[2]
    sign = st[A_SIGN]
    if abs(dot) > 0.2:
        new_sign = 1.0 if dot > 0.0 else -1.0
        if new_sign != sign:
            events |= EV_BRANCH
            sign = new_sign
            st[A_SIGN] = sign
            _restart_flexion_sign(st)
    for k in range(3):
        j2s[k] = sign * j2[k]
    alpha_m = eq39_angle(r1, r2c, j1, j2s, work)
    # zero pose, evaluated with today's axis and its own heading (zero_pose_angle)
    own = _zero_heading_own(st)
    # after a slip (until the next zero pose) the zero pose's orientations are the old mounting's:
    # eq. 3.9 there with the new axis means nothing, and it jumps as that axis moves. The anchor
    # carries the zero over the slip instead (note_reinitialisation)
    slipped = st[A_FLEX_FROZEN] != 0.0
    alpha_0 = 0.0 if slipped else zero_pose_angle(zq, rz, j1, j2s, work, own)
    # ... and without α₀ to take it out, a change of c's basis axis (an axis component crossing
    # another's magnitude: j2 = (-0.142, 0.98, -0.142), 9D walk seed 10) would shift eq. 3.9 by a
    # constant, 93° there, for good. The anchor takes the shift instead
    k1, k2 = c_basis(j1), c_basis(j2s)
    if slipped and st[A_ANCHOR_PENDING] == 0.0 and st[A_CK1] > 0.0:
        k1_old, k2_old = int(st[A_CK1]) - 1, int(st[A_CK2]) - 1
        if k1_old != k1 or k2_old != k2:
            alpha_old = eq39_angle_c(r1, r2c, j1, j2s, k1_old, k2_old, work)
            st[A_ANCHOR] += st[A_FLEX] * wrap_pi(alpha_old - alpha_m)
    st[A_CK1] = k1 + 1.0
    st[A_CK2] = k2 + 1.0
    meas = wrap_pi(alpha_m - alpha_0)
    # what eq. 3.9 read with the previous δ: the difference is δ's correction (fast while the axis
    # is new: δ from a wrong axis is worthless), which the gyro fusion must not low-pass like noise.
    # (A branch change, δ + π, re-targets the output below anyway.)
    d_step = wrap_pi(st[A_DELTA_FULL] - delta_prev)
    meas_shift = 0.0
    if (
        d_step != 0.0
        and abs(d_step) < 0.5 * math.pi
        and not converged
        and spread_rad < AXIS_OK_FACTOR * cfg[K_CONV_HINT]
    ):
        rzp = np.empty((3, 3))
        rotz_matrix(delta_prev, rzp)
        r2c[:, :] = rzp @ r2
        alpha_mp = eq39_angle(r1, r2c, j1, j2s, work)
        alpha_0p = 0.0 if slipped else zero_pose_angle(zq, rzp, j1, j2s, work, own)
        meas_shift = wrap_pi(meas - wrap_pi(alpha_mp - alpha_0p))

    if st[A_FLEX_LOCKED] != 0.0 and st[A_FLEX_FROZEN] == 0.0:
        # f was decided for the axis lines of that time: follow a sign flip of both, decide again
        # when the estimate has moved to other lines (the cloud left a wrong mode it had settled in)
        c1, c2 = _axes_agreement(st, A_LOCK_J1, j1, j2s)
        if abs(c1) < FLEX_RELOCK_COS or abs(c2) < FLEX_RELOCK_COS:
            _restart_flexion_sign(st)
        elif c1 < 0.0 and c2 < 0.0:
            st[A_FLEX] = -st[A_FLEX]
            _store_axes(st, A_LOCK_J1, j1, j2s)
            events |= EV_BRANCH
    if spread_rad < 8.0 * cfg[K_CONV_HINT] and st[A_FLEX_FROZEN] == 0.0:
        st[A_FLEX_POS] = max(st[A_FLEX_POS], meas)
        st[A_FLEX_NEG] = max(st[A_FLEX_NEG], -meas)
        if st[A_FLEX_LOCKED] == 0.0:
            # decide once, on decisive evidence only: a symmetric motion never flips the sign
            big = max(st[A_FLEX_POS], st[A_FLEX_NEG])
            # until then follow the larger excursion (with hysteresis), so the output already has
            # the sign it will keep once locked
            f = st[A_FLEX]
            if big > math.radians(5.0) and (f > 0.0 and st[A_FLEX_NEG] > 1.3 * st[A_FLEX_POS]):
                f = -1.0
            elif big > math.radians(5.0) and (f < 0.0 and st[A_FLEX_POS] > 1.3 * st[A_FLEX_NEG]):
                f = 1.0
            # the lock itself only on excursions measured with a tight cloud (an early, wrong axis
            # can mirror the angle and must not decide the sign for good)
            if spread_rad < 2.0 * cfg[K_CONV_HINT]:
                st[A_LOCK_POS] = max(st[A_LOCK_POS], meas)
                st[A_LOCK_NEG] = max(st[A_LOCK_NEG], -meas)
            big_l = max(st[A_LOCK_POS], st[A_LOCK_NEG])
            small_l = min(st[A_LOCK_POS], st[A_LOCK_NEG])
            if big_l > cfg[K_FLEX_LOCK] and small_l < 0.5 * big_l:
                st[A_FLEX_LOCKED] = 1.0
                f = 1.0 if st[A_LOCK_POS] >= st[A_LOCK_NEG] else -1.0
                _store_axes(st, A_LOCK_J1, j1, j2s)
            if f != st[A_FLEX]:
                st[A_FLEX] = f
                events |= EV_BRANCH
    f = st[A_FLEX]
    if st[A_FLEX_FROZEN] != 0.0 and converged and spread_rad < 0.4 * cfg[K_CONV_HINT]:
        # the axis re-converged after a re-initialisation (sensor slipped): the zero pose was taken
        # with the old mounting. Continue from the held angle for now, then (below) shift the zero
        # so the extended-knee minimum matches the one before the slip.
        # Usually one sensor slipped and the other kept its axis: that one's axis, the one nearer
        # its pre-slip line, tells whether the re-found pair has the opposite sign, which would
        # mirror the angle: f is the pre-slip f times the sign that axis came back with. Only its
        # line must be roughly back (a just re-converged cloud can still be 15° off); a slipped
        # sensor's new, random axis is that near its old line in 13% of slips, and then the
        # unslipped axis, nearer still, usually decides. The check goes on while f is carried over
        # the slip: a tight cloud can still sit in a wrong mode when the zero is anchored (9D walk
        # seed 17: 36° off at a spread of 1.6°, too far to tell, and 3 s later on the axis with j1
        # reversed; keeping f, the walk read mirrored for good, its zero 58° off)
        c1, c2 = _axes_agreement(st, A_PRE_J1, j1, j2s)
        # a zero snapshot (no converged axis then) gives c = 0: no evidence
        kept = c1 if abs(c1) >= abs(c2) else c2
        f_kept = f
        if abs(kept) > SAME_AXIS_COS:
            f_kept = st[A_F_PRE] if kept > 0.0 else -st[A_F_PRE]
        if st[A_ANCHOR_PENDING] != 0.0 or f_kept != f:
            st[A_ANCHOR_PENDING] = 0.0
            f = f_kept
            st[A_FLEX] = f
            # start from the held angle; the window below then matches the extended-knee minimum
            st[A_ANCHOR] = wrap_pi(st[A_ALPHA] - f * meas)
            _store_axes(st, A_LOCK_J1, j1, j2s)  # the new mounting's axis lines carry f from here on
            _open_window(st)
    target = f * meas + st[A_ANCHOR]
    if st[A_ALPHA_INIT] != 0.0:
        # meas is wrapped to ±π; keep the target on the output's own turn, so no reset ever jumps
        # by a full turn
        target = st[A_ALPHA] + wrap_pi(target - st[A_ALPHA])
    if (events and st[A_ANCHOR_PENDING] == 0.0) or st[A_ALPHA_INIT] == 0.0:
        # (while re-converging after a slip the held angle stays: a branch or sign change of the
        # unknown new axis is no reason to jump to its meaningless eq.-3.9 angle)
        st[A_ALPHA] = target
        st[A_ALPHA_INIT] = 1.0
    else:
        rate = f * (
            j2s[0] * g2[0] + j2s[1] * g2[1] + j2s[2] * g2[2] - (j1[0] * g1[0] + j1[1] * g1[1] + j1[2] * g1[2])
        )
        pred = st[A_ALPHA] + dt * rate + f * meas_shift
        gain = min(1.0, dt / (cfg[K_FUSION_TAU] if converged else cfg[K_FUSION_TAU_UNCONV]))
        if st[A_ANCHOR_PENDING] != 0.0:
            # re-converging after a slip: neither eq. 3.9 nor the rate along the (unknown) new axis
            # means anything yet; hold the pre-slip extended-knee angle (see note_reinitialisation)
            pred = st[A_ALPHA]
            gain = 0.0
        st[A_ALPHA] = wrap_pi(pred + gain * wrap_pi(target - pred))  # a knee angle: within ±180°
    if st[A_WIN_LEFT] > 0.0 and converged:
        st[A_WIN_WAIT] += dt
        moved = abs(wrap_pi(st[A_DELTA_FULL] - st[A_WIN_DELTA])) > WIN_DELTA_TOL
        if (spread_rad >= 0.4 * cfg[K_CONV_HINT] or moved) and st[A_WIN_WAIT] < WIN_MAX_WAIT_S:
            # the new axis is not settled: its angle's offset still moves (6D: its heading with it),
            # and a minimum from now would not be the settled angle's. Start the window again
            st[A_WIN_LEFT] = WIN_S
            st[A_WIN_MIN] = math.inf
            st[A_WIN_DELTA] = st[A_DELTA_FULL]
        # the output's minimum, as the ring before the slip holds it (eq. 3.9 alone is noisier, and
        # its minimum lower, while the new axis still settles), unwrapped: with the new axis's
        # offset the output may pass ±180°
        u = st[A_ALPHA]
        if math.isfinite(st[A_WIN_MIN]):
            u = st[A_WIN_U] + wrap_pi(st[A_ALPHA] - st[A_WIN_PREV])
        st[A_WIN_U] = u
        st[A_WIN_PREV] = st[A_ALPHA]
        st[A_WIN_MIN] = min(st[A_WIN_MIN], u)
        st[A_WIN_LEFT] -= dt
        if st[A_WIN_LEFT] <= 0.0 and math.isfinite(st[A_PRE_MIN]) and math.isfinite(st[A_WIN_MIN]):
            shift = st[A_PRE_MIN] - st[A_WIN_MIN]
            st[A_ANCHOR] += shift
            st[A_ALPHA] = wrap_pi(st[A_ALPHA] + shift)
            events |= EV_BRANCH
    if st[A_T] - st[A_BLOCK_T0] >= 1.0:
        st[A_BLOCK_T0] = st[A_T]
        pos = (int(st[A_RING_POS]) + 1) % N_RING
        st[A_RING_POS] = pos
        st[A_RING + pos] = math.inf
        if converged and st[A_ANCHOR_PENDING] == 0.0:
            _store_axes(st, A_SNAP + 6 * pos, j1, j2s)
        else:
            st[A_SNAP + 6 * pos : A_SNAP + 6 * pos + 6] = 0.0
    if converged and st[A_ANCHOR_PENDING] == 0.0 and st[A_WIN_LEFT] <= 0.0:
        slot = A_RING + int(st[A_RING_POS])
        st[slot] = min(st[slot], st[A_ALPHA])
    st[A_BIAS] = math.degrees(wrap_pi(st[A_ANCHOR] - f * alpha_0))  # what is added to f·eq. 3.9
    # an impossible knee angle under an undecided branch: the other branch it is (see max_plausible_deg)
    cur = int(st[A_BRANCH])
    roughly = spread_rad < AXIS_OK_FACTOR * cfg[K_CONV_HINT]
    if roughly and abs(st[A_ALPHA]) > cfg[K_MAX_PLAUSIBLE] and not _decisive(cfg, st, cur, False):
        st[A_IMPLAUSIBLE_T] += dt
        if st[A_IMPLAUSIBLE_T] >= cfg[K_IMPLAUSIBLE_HOLD]:
            st[A_IMPLAUSIBLE_T] = 0.0
            st[A_BRANCH] = float(1 - cur)
            st[A_DELTA_FULL] = st[A_DELTA] + st[A_BRANCH] * math.pi
            _restart_flexion_sign(st)
            events |= EV_BRANCH
    else:
        st[A_IMPLAUSIBLE_T] = 0.0
    return events


@nb.njit(cache=True)
def zero_pending(st: FloatArray) -> bool:
    """From an axis re-initialisation until the zero is re-anchored on the new axis (the window
    after re-convergence has closed; it opens again on a later change of branch, or of f when the
    kept axis comes back onto its old line reversed)."""
    return bool(st[A_ANCHOR_PENDING] != 0.0 or st[A_WIN_LEFT] > 0.0)


@nb.njit(cache=True)
def note_reinitialisation(st: FloatArray) -> None:
    """The axis filter re-initialised: keep the recent minimum flexion and the axes from before the
    slip, re-anchor after re-convergence."""
    if st[A_ANCHOR_PENDING] == 0.0:  # a second re-initialisation before re-converging keeps the first
        # the axes of RING_SKIP blocks ago: the slip had already corrupted the estimate by the time
        # it was detected
        slot = A_SNAP + 6 * ((int(st[A_RING_POS]) - RING_SKIP) % N_RING)
        for k in range(6):
            st[A_PRE_J1 + k] = st[slot + k]
        st[A_F_PRE] = st[A_FLEX]
    st[A_ANCHOR_PENDING] = 1.0
    st[A_FLEX_FROZEN] = 1.0
    pos = int(st[A_RING_POS])
    pre = math.inf
    for back in range(RING_SKIP, N_RING):
        pre = min(pre, st[A_RING + (pos - back) % N_RING])
    st[A_PRE_MIN] = pre
    if math.isfinite(pre):
        st[A_ALPHA] = pre  # the slip corrupted the last seconds of output: back to a known pose
    st[A_RING : A_RING + N_RING] = math.inf
    st[A_WIN_LEFT] = 0.0
    st[A_EV_N] = 0.0  # the mounting may have changed: score the branch on new motion only
    st[A_EV_POS] = 0.0
