"""Relative heading from the hinge (cf. Laidig, Schauer & Seel 2017) and its branch, online.

R1 j1 and R2 j2 must point the same way in the horizontal plane, so δ = heading(R1 j1) −
heading(R2 j2) is low-passed on the doubled angle (sign-free, weighted by how horizontal the axis
is). δ is known modulo π: the branch (δ or δ + π) is the one under which the relative angular rate
is parallel to the axis, scored over a window of recent motion (``ev``) and switched on decisive
evidence only; where the gyros cannot tell, the accelerometers' joint-centre fit decides
(``pipeline.joint_center``). See ``pipeline.angle`` for the whole stage.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.angle_state import (
    A_BRANCH,
    A_DELTA,
    A_DELTA_FULL,
    A_E0,
    A_E_T,
    A_EA0,
    A_EA_T,
    A_EV_EVAL,
    A_EV_LAST,
    A_EV_MT,
    A_EV_N,
    A_EV_POS,
    A_EV_RATE,
    A_GD,
    A_HC_C,
    A_HC_S,
    A_JF,
    A_JF_ON,
    A_NORTH_LOST,
    A_PG,
    A_T_CONV,
    EV_BRANCH,
    EV_JOINT,
    K_BRANCH_RATIO,
    K_BRANCH_SEP,
    K_BRANCH_STRONG,
    K_BRANCH_T,
    K_HEADING_TAU,
    K_HEADING_TAU_MIN,
    K_JOINT_LEVER,
    K_JOINT_RATIO,
    K_JOINT_SEP,
    K_JOINT_T,
    K_JOINT_TAU,
    K_JOINT_WEAK,
    N_EV,
    restart_flexion_sign,
)
from pipeline.axis.sphere import dominant_direction
from pipeline.eq39 import (
    matvec,
    quat_to_matrix,
    rotz,
    wrap_pi,
)
from pipeline.joint_center import N_JCOL, joint_row, score_joint_branches

FloatArray = NDArray[np.float64]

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
#: both segments' rates this dominated by one direction over the window: motion about one axis
PLANAR_DOMINANCE = 0.95
#: blocks of the window for the t statistic of the gyro branch evidence (at least 3 rows each)
EV_T_BLOCKS = 8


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

    Where both segments turn about one direction over the window (each segment's rate λmax / trace
    above PLANAR_DOMINANCE) each residual is taken as a share of that branch's own relative-rate
    energy (times the mean squared rate, so the tests keep their scale). In a squat the wrong
    branch's relative rate is the rigid-body mode, thigh and shank turning together, nearly
    cancelling: small, with a small absolute residual, while the right one carries the off-axis
    coupling and soft tissue at the knee's rate; absolute residuals favoured the wrong branch over
    the whole first squat (6D, soft tissue, seed 11). Where the motion turns about several axes the
    plain residual stays (the real hinge moved at random started worse with the share).

    st[A_E_T] := the t statistic of the per-row difference of the two residuals (branch 1 − branch
    0, each from the line and scale above) over up to EV_T_BLOCKS blocks of the window (0 below two
    blocks of 3 rows): how consistently the window favours branch 0 (> 0) or 1 (< 0).
    """
    r = np.empty((3, 3))
    u2b, tmp, v = work[3], work[4], work[5]
    n = int(st[A_EV_N])
    sr = 0.0
    scat = np.zeros((2, 3, 3))
    energy = np.zeros(2)
    seg = np.zeros((2, 3, 3))  # each segment's own rate (earth frame) second moment
    for i in range(n):
        for k in range(6):
            sr += ev[i, k] * ev[i, k]
        for m in range(2):
            for a in range(3):
                for c in range(3):
                    seg[m, a, c] += ev[i, 3 * m + a] * ev[i, 3 * m + c]
        quat_to_matrix(ev[i, 6:10], r)
        for b in range(2):
            rotz(delta + b * math.pi, ev[i, 3:6], u2b)
            for k in range(3):
                tmp[k] = ev[i, k] - u2b[k]
            for k in range(3):
                v[k] = r[0, k] * tmp[0] + r[1, k] * tmp[1] + r[2, k] * tmp[2]
            for a in range(3):
                for c in range(3):
                    scat[b, a, c] += v[a] * v[c]
            energy[b] += v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    planar = min(dominant_direction(seg[0], tmp), dominant_direction(seg[1], tmp)) > PLANAR_DOMINANCE
    lines = np.empty((2, 3))  # the line each branch's residual is taken from
    for b in range(2):
        if own_line:
            lam, vec = np.linalg.eigh(scat[b])
            e = lam[0] + lam[1]
            for k in range(3):
                lines[b, k] = vec[k, 2]
        else:
            # Σ ‖v × j1‖² = tr S − j1ᵀ S j1 (j1 unit)
            e = scat[b, 0, 0] + scat[b, 1, 1] + scat[b, 2, 2]
            for a in range(3):
                for c in range(3):
                    e -= j1[a] * scat[b, a, c] * j1[c]
            for k in range(3):
                lines[b, k] = j1[k]
        if planar:
            # motion about one axis: each branch's residual as a share of its own relative-rate
            # energy (the wrong branch's is the rigid-body mode, small, with a small residual)
            st[A_E0 + b] = max(e, 0.0) / max(energy[b], 1e-12) * (sr / n)
        else:
            st[A_E0 + b] = max(e, 0.0) / n
    st[A_EV_RATE] = sr / n
    # the same residuals row by row, their difference (branch 1 − branch 0) averaged over blocks of
    # the window, and its t statistic: > 0 favours branch 0
    scale0 = 1.0 / max(energy[0], 1e-12) if planar else 1.0
    scale1 = 1.0 / max(energy[1], 1e-12) if planar else 1.0
    n_blocks = min(EV_T_BLOCKS, n // 3)
    st[A_E_T] = 0.0
    if n_blocks < 2:
        return
    per_block = n // n_blocks
    blocks = np.zeros(n_blocks)
    counts = np.zeros(n_blocks)
    for i in range(n):
        quat_to_matrix(ev[i, 6:10], r)
        diff = 0.0
        for b in range(2):
            rotz(delta + b * math.pi, ev[i, 3:6], u2b)
            for k in range(3):
                tmp[k] = ev[i, k] - u2b[k]
            along = 0.0
            norm2 = 0.0
            for k in range(3):
                v[k] = r[0, k] * tmp[0] + r[1, k] * tmp[1] + r[2, k] * tmp[2]
                along += lines[b, k] * v[k]
                norm2 += v[k] * v[k]
            e_row = (norm2 - along * along) * (scale1 if b == 1 else scale0)
            diff += e_row if b == 1 else -e_row
        blk = min(i // per_block, n_blocks - 1)
        blocks[blk] += diff
        counts[blk] += 1.0
    mean = 0.0
    for i in range(n_blocks):
        blocks[i] /= counts[i]
        mean += blocks[i] / n_blocks
    var = 0.0
    for i in range(n_blocks):
        var += (blocks[i] - mean) ** 2 / (n_blocks - 1)
    st[A_E_T] = mean / math.sqrt(var / n_blocks + 1e-300)


@nb.njit(cache=True)
def magnetometer_branch(delta: float) -> int:
    """The branch under which δ + branch·π is nearest 0 (rad): the one magnetometers that share a
    north prefer, their headings already agreeing."""
    return 0 if abs(wrap_pi(delta)) <= 0.5 * math.pi else 1


@nb.njit(cache=True)
def branch_decisive(cfg: FloatArray, st: FloatArray, better: int, strict: bool, switch: bool) -> bool:
    """Does the window clearly favour branch ``better`` over the other one?

    ``strict`` (to overrule the magnetometer): a three times smaller ratio and larger separation;
    an axis a few degrees off in squats already tips the plain test, a heading error of > 90° that
    only this can reveal is rare.

    ``switch`` (the gyros switching on their own): the window must also favour ``better``
    consistently, the t statistic of the per-row difference over blocks of the window (``A_E_T``,
    ``score_branches``) above ``K_BRANCH_T``, or overwhelmingly (a residual below
    ``K_BRANCH_STRONG`` of the other's). A seated extension's sit-down, 6D with soft tissue (seed
    6): the shank barely turns, so the window says nothing about δ, yet the wobble left the wrong
    branch at 0.42 of the right one's residual (t = 1.4); the switch read the first extension
    mirrored. Keeping the current branch against other evidence needs no more than the ratio:
    after a slip a young walking window favouring the right branch 3:1 at t = 1.2 lost to misled
    accelerometers (6D slip set seed 18, 24° after the slip), and on the real hinge after a gap a
    window of 21 rows at a ratio of 0.002 had t = 1.99.
    """
    e_b = st[A_E0 + better]
    e_o = st[A_E0 + 1 - better]
    k = 3.0 if strict else 1.0
    t = st[A_E_T] if better == 0 else -st[A_E_T]
    return bool(
        e_b * k < cfg[K_BRANCH_RATIO] * e_o
        and e_o - e_b > k * cfg[K_BRANCH_SEP] * st[A_EV_RATE]
        and (not switch or t > cfg[K_BRANCH_T] or e_b * k < cfg[K_BRANCH_STRONG] * e_o)
    )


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
def _kept(cfg: FloatArray, st: FloatArray, cur: int, trusted: bool, axis_formed: bool, strict: bool) -> bool:
    """Does the evidence keep branch ``cur`` against a prior or a fit: decisive gyros on a trusted
    axis (``strict`` against the magnetometers' prior), or decisive accelerometers on a cloud
    gathered on one estimate?"""
    gyros = trusted and branch_decisive(cfg, st, cur, strict, False)
    return bool(gyros or (axis_formed and _joint_decisive(cfg, st, cur)))


@nb.njit(cache=True)
def heading_and_branch(
    cfg: FloatArray, st: FloatArray, r1: FloatArray, r2: FloatArray, j1: FloatArray, j2: FloatArray,
    g1: FloatArray, g2: FloatArray, dt: float, moving: bool, converged: bool, mag_recent: bool,
    work: FloatArray, q1: FloatArray, ev: FloatArray, axis_formed: bool, a1: FloatArray, a2: FloatArray,
    jrow: FloatArray, psi_fit: float, psi_early: float,
) -> int:  # fmt: skip
    """Update the hinge-based relative heading δ and its branch. Returns EV_BRANCH on a switch.

    ``jrow`` (N_JCOL,) is scratch for this sample's joint-centre row. ``psi_fit`` (rad, NaN if none)
    is the axis stage's relative-orientation fit of the same heading, branch included, where it is
    decisive (``pipeline.axis.relative.fit_relative``): it then picks the branch nearer to it, since
    it weighs all data so far and not the samples of today's axis. ``psi_early`` (rad, NaN if none) is
    the same fit on less motion than that needs: it switches the branch only where the
    accelerometers lean the same way and the gyros do not decisively keep the current one (the
    first squat of a short recording; alone, an early fit of walking took the rigid-body mode);
    where it keeps the current branch, decisive gyros switch only where the accelerometers lean
    to the switch (two of the three).

    ``axis_formed``: the cloud has gathered on one estimate (``AXIS_FORMED_FACTOR``, 40°), which is
    all the branch evidence needs of the axis: δ from its estimate.

    The branch is re-scored every EV_EVERY_S of motion over the evidence window (``ev``, see N_EV)
    with today's axis and δ; without magnetometers sooner and more often while the window is young
    (EV_MIN_ROWS_EARLY).

    Both low-passes run fast while the axis is not converged (old δ from a wrong axis is worthless)
    and slow down to their full time constants over the seconds after convergence.
    """
    st[A_T_CONV] = st[A_T_CONV] + dt if converged else 0.0
    h1, h2, u1, u2 = work[0], work[1], work[2], work[3]
    matvec(r1, j1, h1)
    matvec(r2, j2, h2)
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
            matvec(r1, g1, u1)
            matvec(r2, g2, u2)
            for k in range(3):
                ev[pos, k] = u1[k]
                ev[pos, 3 + k] = u2[k]
            for k in range(4):
                ev[pos, 6 + k] = q1[k]
            for k in range(N_JCOL):
                ev[pos, EV_JOINT + k] = st[A_JF + N_JCOL + k]
            st[A_EV_POS] = (pos + 1) % N_EV
            st[A_EV_N] = min(st[A_EV_N] + 1.0, N_EV)
        if st[A_NORTH_LOST] != 0.0 and st[A_EV_N] >= EV_EARLY_ROWS:
            st[A_NORTH_LOST] = 0.0
        lost = st[A_NORTH_LOST] != 0.0
        young = not mag_recent and st[A_EV_N] < EV_EARLY_ROWS and not lost
        every = EV_EVERY_EARLY_S if young else EV_EVERY_S
        if st[A_EV_MT] - st[A_EV_EVAL] >= every and st[A_EV_N] >= (
            EV_EARLY_ROWS if lost else EV_MIN_ROWS_EARLY if young else EV_MIN_ROWS
        ):
            st[A_EV_EVAL] = st[A_EV_MT]
            score_branches(st, ev, j1, st[A_DELTA], work, not converged)
            score_joint_branches(
                ev[:, EV_JOINT:], int(st[A_EV_N]), st[A_DELTA], cfg[K_JOINT_LEVER], st[A_EA0 : A_EA0 + 3]
            )
            cur = int(st[A_BRANCH])
            other = 1 - cur
            # the scores are only as good as the δ they use: the gyro evidence decides only on a
            # cloud gathered on one estimate (``axis_formed``) without a magnetometer, a converged axis
            # to overrule the magnetometer's prior
            trusted = converged if mag_recent else axis_formed
            # the early fit, where there is one, keeps the current branch or is against it
            has_early = psi_early == psi_early
            early_keeps = has_early and abs(wrap_pi(st[A_DELTA] + cur * math.pi - psi_early)) <= 0.5 * math.pi
            # an early fit against the current branch that the accelerometers lean to, the gyros not
            # decisively against it ...
            early = (
                has_early
                and not early_keeps
                and _joint_favours(cfg, st, other)
                and not (trusted and branch_decisive(cfg, st, cur, False, False))
            )
            # ... or decisive gyros the accelerometers do not clearly contradict (in near-planar
            # motion the gyro residuals differ by axis error and soft tissue only, the knee's
            # acceleration does not); against an early fit that keeps the current branch, only where
            # the accelerometers lean to the switch: two of the three evidences. The gyro window is
            # scored with today's axis, which moves while the cloud settles; the fit weighs all data
            # so far (6D squats from the first step, seed 9: the cloud moved 17-21° off at t = 1.8 s,
            # the gyros switched against a fit with flip ratio 51 and switched back 0.4 s later; the
            # angle read 60° low in between)
            gyros = (
                trusted
                and branch_decisive(cfg, st, other, mag_recent, True)
                and not _joint_favours(cfg, st, cur)
                and (not early_keeps or _joint_favours(cfg, st, other))
            )
            # ... and where the gyros do not keep the current branch, the knee's acceleration as seen
            # from both sensors (planar motion about a horizontal axis: the gyros cannot tell). The
            # joint-centre fit uses δ, not the axis: a cloud gathered on one estimate will do
            accel = (
                axis_formed
                and not (trusted and branch_decisive(cfg, st, cur, False, False))
                and _joint_decisive(cfg, st, other)
            )
            if psi_fit == psi_fit:
                # ... unless the gyros decisively keep the current branch on a trusted axis: then the
                # fit is what is wrong (9D walk seed 15: after a slip it settled 207° off the true
                # heading of 0.4°, flip ratio 16-18, against a gyro window 1500 times in favour of
                # the current branch; it switched, and the walk read 52° off from then on), or the
                # accelerometers do (6D walk with soft tissue, seed 4, 10 s from the first step: the
                # fit moved to the other branch's heading at 4.7 s, flip ratio 20, against a
                # joint-centre window 3.6 times in favour of the current branch, t = -8; it
                # switched and read 25° off)
                kept = _kept(cfg, st, cur, trusted, axis_formed, False)
                if abs(wrap_pi(st[A_DELTA] + cur * math.pi - psi_fit)) > 0.5 * math.pi and not kept:
                    st[A_BRANCH] = float(other)
                    restart_flexion_sign(st)
                    events |= EV_BRANCH
            elif early or gyros:
                st[A_BRANCH] = float(other)
                restart_flexion_sign(st)
                events |= EV_BRANCH
            elif mag_recent:
                # both sensors see the magnetic field: their headings already agree, δ ≈ 0 is the
                # natural branch; only decisive gyro evidence (a disturbed field) overrides it
                preferred = magnetometer_branch(st[A_DELTA])
                # ... and so do the accelerometers (a seated extension with one sensor's north turned
                # from the first sample: neither the gyros nor the relative-orientation fit can
                # refute it there, the knee's acceleration can)
                kept = _kept(cfg, st, cur, trusted, axis_formed, True)
                if preferred != cur and not kept:
                    st[A_BRANCH] = float(preferred)
                    restart_flexion_sign(st)
                    events |= EV_BRANCH
                elif preferred == cur and accel:
                    st[A_BRANCH] = float(other)
                    restart_flexion_sign(st)
                    events |= EV_BRANCH
            elif accel:
                st[A_BRANCH] = float(other)
                restart_flexion_sign(st)
                events |= EV_BRANCH
    st[A_DELTA_FULL] = st[A_DELTA] + st[A_BRANCH] * math.pi
    return events
