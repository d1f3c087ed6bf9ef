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
   impossible angle (> 160°) on an undecided branch switches it. j2's sign s then follows from the
   3-D agreement of R1 j1 and Rz(δ) R2 j2.
3. **Eq. 3.9**: α_m = signed angle between R1(j1 × c) and Rz(δ)R2(s j2 × c) about the joint axis;
   α = f·(α_m − α_m(zero pose)). The zero-pose term is re-evaluated with the current axis, so a
   refined axis never leaves a stale bias. f = ±1 makes flexion positive (the knee flexes much
   further than it hyper-extends from the zero pose).
4. **Gyro fusion** (CMR with gyro integration, thesis 2.3.2): α̇ = f·(s j2·g2 − j1·g1), integrated
   and pulled towards the eq.-3.9 angle with time constant τ (complementary filter).

The zero pose (a pose of known angle, standing straight = 0°) is set explicitly (a request averaged
over the current or last still window) or automatically from the first still period at the start.

Steps 1-2 are ``pipeline.heading``, the zero pose ``pipeline.zero_pose``, eq. 3.9 itself
``pipeline.eq39``, and the arrays all of them share ``pipeline.angle_state``. This module is steps
3-4 per sample (``angle_step``: j2's sign, f, the fusion, the zero carried over a sensor slip) and
what the kernel tells the stage between samples (a gap, a re-initialisation).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.angle_state import (
    A_ALPHA,
    A_ALPHA_INIT,
    A_ANCHOR,
    A_ANCHOR_PENDING,
    A_BIAS,
    A_BLOCK_T0,
    A_BRANCH,
    A_CK1,
    A_CK2,
    A_DELTA,
    A_DELTA_FULL,
    A_E0,
    A_E1,
    A_E_T,
    A_EV_N,
    A_EV_POS,
    A_F_PRE,
    A_FLEX,
    A_FLEX_FROZEN,
    A_FLEX_LOCKED,
    A_FLEX_NEG,
    A_FLEX_POS,
    A_FLEX_SPREAD,
    A_HC_C,
    A_HC_S,
    A_IMPLAUSIBLE_T,
    A_JF_ON,
    A_LOCK_DELTA,
    A_LOCK_J1,
    A_LOCK_NEG,
    A_LOCK_POS,
    A_MAG_REFUTED,
    A_NORTH_LOST,
    A_PRE_J1,
    A_PRE_MIN,
    A_RING,
    A_RING_POS,
    A_SIGN,
    A_SNAP,
    A_T,
    A_T_CONV,
    A_WIN_DELTA,
    A_WIN_LEFT,
    A_WIN_MIN,
    A_WIN_PREV,
    A_WIN_U,
    A_WIN_WAIT,
    AXIS_FORMED_FACTOR,
    AXIS_OK_FACTOR,
    EV_BRANCH,
    K_CONV_HINT,
    K_FLEX_LOCK,
    K_FUSION_TAU,
    K_FUSION_TAU_UNCONV,
    K_IMPLAUSIBLE_HOLD,
    K_IMPOSSIBLE,
    K_IMPOSSIBLE_HOLD,
    K_MAX_PLAUSIBLE,
    N_RING,
    RING_SKIP,
    WIN_S,
    axes_agreement,
    open_window,
    restart_flexion_sign,
    store_axes,
)
from pipeline.eq39 import (
    c_basis,
    eq39_angle,
    eq39_angle_c,
    matvec,
    rotz_matrix,
    wrap_pi,
)
from pipeline.heading import (
    branch_decisive,
    magnetometer_branch,
)
from pipeline.zero_pose import (
    zero_heading_own,
    zero_pose_angle,
)

FloatArray = NDArray[np.float64]

SAME_AXIS_COS = math.cos(math.radians(30.0))  # an axis that did not slip is back within this

#: s after re-convergence from which the window takes the axis as it is, settled or not (a knee
#: whose cloud stays wide must get its zero back too)
WIN_MAX_WAIT_S = 15.0
#: ... and it starts again while δ moves more than this (rad) within it: a heading that still
#: relaxes onto the new axis moves the angle's offset with it (9D walk seed 19: δ settling over 8 s
#: after re-convergence, the zero came back 6.3° off)
WIN_DELTA_TOL = math.radians(1.0)
FLEX_RELOCK_COS = math.cos(math.radians(20.0))  # the locked f belongs to the axis lines it was decided on
#: ... and to the relative heading it was decided under: δ + branch·π more than this (rad) from the
#: heading of the lock, which follows it with FLEX_LOCK_DELTA_TAU_S, decides f again. A δ that still
#: relaxes onto a new axis moves eq. 3.9 with it: a seated extension with 15° of off-axis rotation
#: (9D, seed 0) locked f 0.15 s after the axis jumped onto the right lines, while δ still lay 90°
#: off, and δ then moved 89° in 0.5 s: the extension read mirrored for good (130° RMSE)
FLEX_RELOCK_DELTA = math.radians(30.0)
#: s, how slowly the lock's heading follows δ: a 6D heading drift of degrees per minute never
#: decides f again, a heading that jumps does
FLEX_LOCK_DELTA_TAU_S = 10.0


@nb.njit(cache=True)
def note_gap(st: FloatArray) -> None:
    """The data had a gap and the orientation filters restarted from the next sample: their headings
    (and so δ) start afresh. Re-estimate the heading quickly and re-sync the angle to eq. 3.9."""
    st[A_HC_C] = 0.0
    st[A_HC_S] = 0.0
    st[A_E0] = 0.0
    st[A_E1] = 0.0
    st[A_E_T] = 0.0
    st[A_EV_N] = 0.0  # the window's rows are in the old headings' frames
    st[A_EV_POS] = 0.0
    st[A_T_CONV] = 0.0
    st[A_ALPHA_INIT] = 0.0
    st[A_JF_ON] = 0.0


@nb.njit(cache=True)
def note_north_lost(st: FloatArray) -> None:
    """The magnetometers were just dropped (``pipeline.mag_frame``): the branch evidence window's
    rows are in the headings they set, which were not one north. Forget them; the branch is then
    re-scored on EV_EARLY_ROWS (2 s) of new motion, not sooner (``heading_and_branch``). δ and the
    branch stay: the filters keep the heading they had."""
    st[A_E0] = 0.0
    st[A_E1] = 0.0
    st[A_E_T] = 0.0
    st[A_EV_N] = 0.0
    st[A_EV_POS] = 0.0
    st[A_NORTH_LOST] = 1.0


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
    matvec(r1, j1, h1)
    matvec(r2c, j2, h2)
    dot = h1[0] * h2[0] + h1[1] * h2[1] + h1[2] * h2[2]
    sign = st[A_SIGN]
    if abs(dot) > 0.2:
        new_sign = 1.0 if dot > 0.0 else -1.0
        if new_sign != sign:
            events |= EV_BRANCH
            sign = new_sign
            st[A_SIGN] = sign
            restart_flexion_sign(st)
    for k in range(3):
        j2s[k] = sign * j2[k]
    alpha_m = eq39_angle(r1, r2c, j1, j2s, work)
    # zero pose, evaluated with today's axis and its own heading (zero_pose_angle)
    own = zero_heading_own(st)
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
        # or δ has jumped away from the heading it was decided under
        c1, c2 = axes_agreement(st, A_LOCK_J1, j1, j2s)
        follow = min(1.0, dt / FLEX_LOCK_DELTA_TAU_S)
        st[A_LOCK_DELTA] += follow * wrap_pi(st[A_DELTA_FULL] - st[A_LOCK_DELTA])
        if (
            abs(c1) < FLEX_RELOCK_COS
            or abs(c2) < FLEX_RELOCK_COS
            or abs(wrap_pi(st[A_DELTA_FULL] - st[A_LOCK_DELTA])) > FLEX_RELOCK_DELTA
        ):
            restart_flexion_sign(st)
        elif c1 < 0.0 and c2 < 0.0:
            st[A_FLEX] = -st[A_FLEX]
            store_axes(st, A_LOCK_J1, j1, j2s)
            events |= EV_BRANCH
    if spread_rad < AXIS_FORMED_FACTOR * cfg[K_CONV_HINT] and st[A_FLEX_FROZEN] == 0.0:
        if st[A_FLEX_SPREAD] == 0.0 or spread_rad < 0.5 * st[A_FLEX_SPREAD]:
            # excursions read under a cloud twice as wide as today's are dropped: its axis can read
            # an excursion mirrored or magnified, and the hysteresis below would keep f on them
            # (the real hinge mounted at random, trial 5, seed 0, with the branch scored from a
            # 37° cloud: f stayed mirrored for 0.6 s after the cloud was within 7°)
            st[A_FLEX_POS] = 0.0
            st[A_FLEX_NEG] = 0.0
            st[A_FLEX_SPREAD] = max(spread_rad, 1e-9)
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
                store_axes(st, A_LOCK_J1, j1, j2s)
                st[A_LOCK_DELTA] = st[A_DELTA_FULL]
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
        c1, c2 = axes_agreement(st, A_PRE_J1, j1, j2s)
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
            store_axes(st, A_LOCK_J1, j1, j2s)  # the new mounting's axis lines carry f from here on
            st[A_LOCK_DELTA] = st[A_DELTA_FULL]
            open_window(st)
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
            store_axes(st, A_SNAP + 6 * pos, j1, j2s)
        else:
            st[A_SNAP + 6 * pos : A_SNAP + 6 * pos + 6] = 0.0
    if converged and st[A_ANCHOR_PENDING] == 0.0 and st[A_WIN_LEFT] <= 0.0:
        slot = A_RING + int(st[A_RING_POS])
        st[slot] = min(st[slot], st[A_ALPHA])
    st[A_BIAS] = math.degrees(wrap_pi(st[A_ANCHOR] - f * alpha_0))  # what is added to f·eq. 3.9
    # an impossible knee angle under an undecided branch: the other branch it is (see max_plausible_deg)
    cur = int(st[A_BRANCH])
    roughly = spread_rad < AXIS_OK_FACTOR * cfg[K_CONV_HINT]
    kept = branch_decisive(cfg, st, cur, False, False)
    if roughly and abs(st[A_ALPHA]) > cfg[K_MAX_PLAUSIBLE] and not kept:
        # beyond the impossible limit the hold runs down in K_IMPOSSIBLE_HOLD instead
        speed = 1.0
        if abs(st[A_ALPHA]) > cfg[K_IMPOSSIBLE]:
            speed = cfg[K_IMPLAUSIBLE_HOLD] / max(cfg[K_IMPOSSIBLE_HOLD], 1e-6)
        st[A_IMPLAUSIBLE_T] += dt * speed
        if st[A_IMPLAUSIBLE_T] >= cfg[K_IMPLAUSIBLE_HOLD]:
            st[A_IMPLAUSIBLE_T] = 0.0
            if cur == magnetometer_branch(st[A_DELTA]):
                # the branch the magnetometers prefer (δ + branch·π ≈ 0) is the impossible one: their
                # relative heading is about 180° off, and they must not take it back (see kernel)
                st[A_MAG_REFUTED] = 1.0
            st[A_BRANCH] = float(1 - cur)
            st[A_DELTA_FULL] = st[A_DELTA] + st[A_BRANCH] * math.pi
            restart_flexion_sign(st)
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
