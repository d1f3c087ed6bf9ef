"""The angle stage's flat state: array layouts, tuning, and the resets several of its steps share.

The compiled stages (``pipeline.heading``, ``pipeline.zero_pose``, ``pipeline.angle``) keep all they
remember in three arrays, so that ``pipeline.kernel`` can carry them across blocks and the online
pipeline gives the batch numbers: the scalars ``st`` (N_ASTATE,) indexed by the A_* constants, the
zero-pose quaternion rows ``zq`` (6, 4) (ZQ1 ... LAST2) and the branch-evidence window ``ev``
(N_EV, EV_JOINT + N_JCOL). Their tuning is ``AngleParams``, flattened by ``to_array`` into ``cfg``
indexed by the K_* constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.joint_center import N_JCOL
from pipeline.timebase import MAX_GAP_S

GRAVITY_M_S2 = 9.81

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
K_IMPOSSIBLE = 22
K_IMPOSSIBLE_HOLD = 23
K_BRANCH_T = 24
K_BRANCH_STRONG = 25
N_KCFG = 26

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
A_LOCK_DELTA = A_F_PRE + 1  # δ + branch·π (rad) that f was locked under, following δ slowly
A_MAG_REFUTED = A_LOCK_DELTA + 1  # 1: the magnetometers' branch read an impossible angle (for good)
A_NORTH_LOST = A_MAG_REFUTED + 1  # 1: the magnetometers were dropped (the branch then scored as usual)
A_FLEX_SPREAD = A_NORTH_LOST + 1  # axis spread (rad) A_FLEX_POS / NEG were gathered from (0: none yet)
A_E_T = A_FLEX_SPREAD + 1  # t statistic of the gyro branch residuals' difference (> 0 favours branch 0)
A_REST_N = A_E_T + 1  # 2 slots: each sensor's ‖acc‖ at rest (m/s²), see zero_pose.is_still
N_ASTATE = A_REST_N + 2
EV_JOINT = 10  # first joint-evidence column of the window rows


# branch-evidence window (N_EV, 34): one row per EV_SPACING_S of motion: u1 = R1 g1, u2 = R2 g2 (rad/s,
# each sensor's own earth frame) and q1 (wxyz). It is re-scored with the *current* axis and δ, so
# evidence gathered while the axis was still wrong never outvotes what the converged axis says.
# Columns EV_JOINT: hold the accelerometer evidence of pipeline.joint_center (joint_row).
N_EV = 512


# the axis is "roughly known" once its cloud is within this many convergence spreads (20°): δ's
# correction reaches the output at once, an impossible angle switches the branch. (Until session 26
# also the gate of the branch evidence, 3 until session 17: in the first squat without
# magnetometers the accelerometers decided 0.2 s before the cloud was within 15°, BENCHMARKS.md)
AXIS_OK_FACTOR = 4.0
# the cloud has gathered on one estimate once it is within this many convergence spreads (40°; the
# uniform start reads 55°, a cloud with a quarter of its weight in another mode 30°): what needs
# only that the estimate means something (the branch scores before convergence, which fit each
# branch its own line and need only δ from the estimate; f following the larger excursion)
AXIS_FORMED_FACTOR = 8.0


#: s of settled axis after re-convergence whose minimum output re-anchors the zero after a slip
WIN_S = 4.0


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
    # ... and, for the gyros to switch on their own, consistently so over the window: the t
    # statistic of the per-row difference over blocks of it (``pipeline.heading.score_branches``)
    # at least this. Soft tissue, off-axis rotation and an axis still being found leave both
    # branches off the line by amounts that differ at random, block to block; a segment that barely
    # turns (the shank in a sit-down) leaves nothing else
    branch_t_min: float = 2.0
    # ... unless the residual is below this share of the other's (by so much that a few quiet blocks
    # cannot hide it: the real hinge after a gap, a window of 0.4 s at a ratio of 0.002, t = 2.0)
    branch_strong_ratio: float = 0.25
    fusion_tau_s: float = 0.3
    # while the axis is uncertain the gyro rate along it is as wrong as eq. 3.9: follow eq. 3.9 at
    # about the same pace, so the output catches up as soon as the axis is found
    fusion_tau_unconverged_s: float = 0.3
    still_gyro_rad_s: float = 0.15
    # | ‖acc‖ − n | below this for both sensors, n each sensor's ‖acc‖ at rest: g, then followed
    # while its gyroscopes are still (an uncalibrated accelerometer reads g off by its offset's
    # share along gravity: the MPU-9250 allows ±0.8 m/s² per axis; pipeline.zero_pose.is_still)
    still_acc_m_s2: float = 0.6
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
    # horizontal. An angle beyond this for implausible_hold_s, with the branch undecided, switches it
    # (a knee flexes to 160° at most, passively; 170° until session 22, where the wrong branch of a
    # seated extension with soft tissue hovered about 170-172° for 1.7 s, resetting the hold)
    max_plausible_deg: float = 160.0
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
    # beyond this no knee goes, whatever the noise (10° past the passive limit): the hold above runs
    # down in impossible_hold_s. The wrong branch of a seated extension without a magnetometer reads
    # the seated angle plus the extension (seated at 88°, a full extension reads 176°); 0.5 s of it
    # was most of the first extension (simulated, 6D with soft tissue: 4 of 24 seeds read 20-23° over
    # the whole recording, the angle near 180° for 0.5-1 s; BENCHMARKS.md, session 23)
    impossible_deg: float = 170.0
    impossible_hold_s: float = 0.1

    def to_array(self) -> FloatArray:
        c = np.zeros(N_KCFG)
        c[K_HEADING_TAU] = self.heading_tau_s
        c[K_HEADING_TAU_MIN] = self.heading_tau_min_s
        c[K_BRANCH_RATIO] = self.branch_switch_ratio
        c[K_BRANCH_SEP] = self.branch_min_separation
        c[K_BRANCH_T] = self.branch_t_min
        c[K_BRANCH_STRONG] = self.branch_strong_ratio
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
        c[K_IMPOSSIBLE] = math.radians(self.impossible_deg)
        c[K_IMPOSSIBLE_HOLD] = self.impossible_hold_s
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
    st[A_REST_N] = st[A_REST_N + 1] = GRAVITY_M_S2
    zq = np.zeros((6, 4))
    zq[ZQ1, 0] = zq[ZQ2, 0] = 1.0
    return st, zq, np.zeros((N_EV, EV_JOINT + N_JCOL))


@nb.njit(cache=True)
def store_axes(st: FloatArray, base: int, j1: FloatArray, j2s: FloatArray) -> None:
    """st[base : base + 6] := j1, s·j2 (the layout of A_LOCK_J1, A_PRE_J1 and the A_SNAP slots)."""
    for k in range(3):
        st[base + k] = j1[k]
        st[base + 3 + k] = j2s[k]


@nb.njit(cache=True)
def axes_agreement(st: FloatArray, base: int, j1: FloatArray, j2s: FloatArray) -> tuple[float, float]:
    """Cosines between (j1, s·j2) and the pair stored at st[base : base + 6] (0 for a zero pair)."""
    c1 = j1[0] * st[base] + j1[1] * st[base + 1] + j1[2] * st[base + 2]
    c2 = j2s[0] * st[base + 3] + j2s[1] * st[base + 4] + j2s[2] * st[base + 5]
    return c1, c2


@nb.njit(cache=True)
def open_window(st: FloatArray) -> None:
    """(Re)open the window that re-anchors the zero after a slip: WIN_S of settled motion from now,
    its minimum and its waiting time from scratch, δ's drift measured from today's."""
    st[A_WIN_LEFT] = WIN_S
    st[A_WIN_MIN] = math.inf
    st[A_WIN_WAIT] = 0.0
    st[A_WIN_DELTA] = st[A_DELTA_FULL]


@nb.njit(cache=True)
def restart_flexion_sign(st: FloatArray) -> None:
    """The angle's geometry changed (branch or j2 sign): decide f again from new excursions.

    Not after a re-initialisation (until the next zero pose): the excursions would be measured
    against a zero pose of the old mounting; f is carried over the slip instead (see angle_step).
    There the anchor that carries the zero belongs to the old geometry: the window that re-anchors
    it opens again (6D walk seed 8: re-anchored on the wrong branch, which the gyros refuted 3 s
    later, and the zero stayed 69° off).
    """
    if st[A_FLEX_FROZEN] != 0.0:
        if st[A_ANCHOR_PENDING] == 0.0 and math.isfinite(st[A_PRE_MIN]):
            open_window(st)
        return
    st[A_FLEX_LOCKED] = 0.0
    st[A_FLEX_POS] = 0.0
    st[A_FLEX_NEG] = 0.0
    st[A_FLEX_SPREAD] = 0.0
    st[A_LOCK_POS] = 0.0
    st[A_LOCK_NEG] = 0.0
