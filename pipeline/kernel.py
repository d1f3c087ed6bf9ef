"""The per-sample loop of the whole pipeline after orientation, compiled with numba.

``run_block`` processes n ≥ 1 samples; the online ``KneePipeline.update`` calls it with n = 1 and the
batch ``process`` with the whole recording, so both give the same numbers for the same seed.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.angle import angle_step, note_reinitialisation, zero_pending
from pipeline.angle_state import (
    A_ALPHA,
    A_BIAS,
    A_DELTA_FULL,
    A_MAG_REFUTED,
    A_MAG_T,
    A_PREV_T,
    A_SIGN,
    A_T,
    AXIS_FORMED_FACTOR,
    EV_BRANCH,
    EV_ZERO_POSE,
    K_CONV_HINT,
    K_MAX_DT,
)
from pipeline.axis.filter_state import (
    C_MH_OBS_MIN,
    C_MODEL,
    C_ORI_BRANCH,
    EV_REINIT,
    S_CONVERGED,
    S_MH_OBS,
    S_MH_PSI,
    S_ORI_FLIP,
    S_ORI_PSI,
    S_SPREAD1,
    S_SPREAD2,
)
from pipeline.axis.model import THESIS
from pipeline.axis.particle_filter import axis_step, relative_fit_rests_on, relative_fit_settled
from pipeline.eq39 import quat_to_matrix, rotz_matrix, wrap_pi
from pipeline.heading import heading_and_branch
from pipeline.joint_center import N_JCOL
from pipeline.rom import R_MAX, R_MIN, R_REPS, rom_restart, rom_step
from pipeline.zero_pose import is_still, track_zero_pose

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

MAG_REFUTED_RAD = math.radians(45.0)  # see run_block: the magnetometers' relative heading is refuted
EARLY_FIT_S = 0.5  # s of motion from which the relative-orientation fit may hint at the branch


# output columns of run_block
O_ANGLE = 0
O_J1 = 1  # 1:4
O_J2 = 4  # 4:7, signed so that R1 j1 ≈ R2 j2
O_SPREAD = 7
O_CONVERGED = 8
O_STILL = 9
O_EVENTS = 10
O_BIAS = 11
O_ROM_MIN = 12
O_ROM_MAX = 13
O_REPS = 14
O_REP_ROM = 15
O_DELTA = 16
O_ZERO_PENDING = 17  # 1.0 while angle.zero_pending
N_OUT = 18

EV_REP = 64


@nb.njit(cache=True)
def run_block(
    acfg: FloatArray, asc: FloatArray,
    p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray, ll: FloatArray, anc: IntArray,
    tmp1: FloatArray, tmp2: FloatArray, est: FloatArray, m1: FloatArray, m2: FloatArray,
    dir1: FloatArray, dir2: FloatArray, buf: FloatArray, stat: FloatArray, rel: FloatArray, hd: FloatArray,
    mr: FloatArray,
    kcfg: FloatArray, kst: FloatArray, zq: FloatArray, ev: FloatArray, rcfg: FloatArray, rst: FloatArray,
    t: FloatArray, g1: FloatArray, a1: FloatArray, g2: FloatArray, a2: FloatArray,
    gi1: FloatArray, gi2: FloatArray,
    q1: FloatArray, q2: FloatArray, mag: FloatArray, sat: FloatArray, rng: np.random.Generator,
    out: FloatArray,
) -> None:  # fmt: skip
    """Process samples t (n,) s; g, a (n, 3) rad/s, m/s² in sensor frames; q (n, 4) q_earth_sensor;
    mag (n,) 1.0 where both sensors delivered a magnetometer sample; sat (n,) 1.0 where saturated
    gyroscope readings were rebuilt from the hinge (``pipeline.gyro_saturation``): the axis filter
    learns nothing from the row, whose rates were made to fit the current axis; they still feed the
    angle stage. (Saturated rows left as read still count: where the clipped component lies along
    the axis, as in the usual strap placement, it drops out of the constraints' cross products.)
    gi (n, 3) rad/s are the rates the orientation filters integrated over each row's interval: g,
    except over an interval that lost samples (``pipeline.timebase.bridge_lost_samples``); the
    angle stage's gyro fusion integrates them.

    Writes out (n, N_OUT), see the O_* columns.
    """
    r1 = np.empty((3, 3))
    r2 = np.empty((3, 3))
    r2c = np.empty((3, 3))
    rz = np.empty((3, 3))
    work = np.empty((6, 3))
    jrow = np.empty(N_JCOL)
    j2s = np.empty(3)
    d1 = np.zeros(3)
    d2 = np.zeros(3)
    thesis = int(acfg[C_MODEL]) == THESIS  # relative rates with the angle stage's heading
    for k in range(t.shape[0]):
        prev = kst[A_PREV_T]
        dt = t[k] - prev if prev == prev else 0.0
        kst[A_PREV_T] = t[k]
        dt = min(max(dt, 0.0), kcfg[K_MAX_DT])
        kst[A_T] += dt
        quat_to_matrix(q1[k], r1)
        quat_to_matrix(q2[k], r2)
        still = is_still(kcfg, kst, dt, g1[k], g2[k], a1[k], a2[k])
        events = track_zero_pose(kcfg, kst, zq, t[k], still, q1[k], q2[k])
        if mag[k] != 0.0:
            kst[A_MAG_T] = t[k]
        mag_recent = t[k] - kst[A_MAG_T] < 1.0
        # the magnetometers' relative heading as the hinge sees it: the gyros' fit of it (where they
        # can see it) or the relative-orientation fit (once trusted; its ψ̂ includes the branch).
        # Off by more than MAG_REFUTED_RAD, their north is not one north (a local field, a magnet
        # near one sensor, from the first sample on): the angle stage then treats the recording as
        # 6D, and a preference for δ ≈ 0 no longer picks the wrong branch past 90°. (With agreeing
        # magnetometers neither fit fires in any benchmark case: accuracy.py is bit-identical.)
        fit_ok = relative_fit_settled(acfg, asc, rel)
        beats_flip = asc[S_ORI_FLIP] > acfg[C_ORI_BRANCH]  # ψ̂ beats ψ̂ + π decisively
        decisive_fit = fit_ok and beats_flip
        # So is a branch they prefer that read an impossible knee angle (A_MAG_REFUTED, angle_step):
        # otherwise they take it back at the next scoring, and the angle stage switches again 0.5 s
        # later (seated extensions, sensor 2's magnetometer in other axes until it is dropped:
        # 173° for seconds at a time between switches, 90° RMSE after 10 s on seed 1)
        refuted = (
            (asc[S_MH_OBS] > acfg[C_MH_OBS_MIN] and abs(asc[S_MH_PSI]) > MAG_REFUTED_RAD)
            or (fit_ok and abs(wrap_pi(asc[S_ORI_PSI])) > MAG_REFUTED_RAD)
            or kst[A_MAG_REFUTED] != 0.0
        )
        mag_ok = mag_recent and not refuted
        # the branch evidence needs the axis only through δ (before convergence each branch is
        # scored on its own line): a cloud gathered on one estimate will do. Free leg motion, 6D,
        # seed 0: the estimate within 6° of both axes (j2 briefly 13-25°) for 0.5 s at spreads of
        # 24-44° (a minority of particles elsewhere), the branch wrong and waiting for 20°, the
        # output at half the angle
        axis_formed = (
            asc[S_CONVERGED] != 0.0
            or max(asc[S_SPREAD1], asc[S_SPREAD2]) < AXIS_FORMED_FACTOR * kcfg[K_CONV_HINT]
        )
        # the relative-orientation fit's heading, branch included, where it is decisive: on seconds
        # of data (just after a re-initialisation a fit on half a second of walking can look like
        # a squat's rigid-body mode), and without magnetometers (with them their north decides)
        psi_fit = asc[S_ORI_PSI] if decisive_fit and not mag_ok else math.nan
        # ... and before those seconds, the same fit as a hint the accelerometers must confirm
        early = (
            not fit_ok and not mag_ok and beats_flip and relative_fit_rests_on(acfg, asc, rel, EARLY_FIT_S)
        )
        psi_early = asc[S_ORI_PSI] if early else math.nan
        delta_prev = kst[A_DELTA_FULL]
        events |= heading_and_branch(
            kcfg, kst, r1, r2, est[0], est[1], g1[k], g2[k], dt, not still, asc[S_CONVERGED] != 0.0,
            mag_ok, work, q1[k], ev, axis_formed, a1[k], a2[k], jrow, psi_fit, psi_early,
        )  # fmt: skip
        rotz_matrix(kst[A_DELTA_FULL], rz)
        if thesis:
            r2c[:, :] = rz @ r2
            r12 = r1.T @ r2c  # sensor 2 -> sensor 1
            for i in range(3):
                d1[i] = g1[k, i] - (r12[i, 0] * g2[k, 0] + r12[i, 1] * g2[k, 1] + r12[i, 2] * g2[k, 2])
                d2[i] = g2[k, i] - (r12[0, i] * g1[k, 0] + r12[1, i] * g1[k, 1] + r12[2, i] * g1[k, 2])
        if dt > 0.0 and sat[k] == 0.0:
            events |= axis_step(
                acfg, asc, p1, p2, logw, w, ll, anc, tmp1, tmp2, est, m1, m2, dir1, dir2,
                g1[k], g2[k], d1, d2, dt, rng, buf, r1, r2, rz, stat, mag_recent, rel, hd, mr,
            )  # fmt: skip
            if events & EV_REINIT:
                note_reinitialisation(kst)
        converged = asc[S_CONVERGED] != 0.0
        events |= angle_step(
            kcfg,
            kst,
            zq,
            r1,
            r2,
            est[0],
            est[1],
            gi1[k],
            gi2[k],
            dt,
            converged,
            max(asc[S_SPREAD1], asc[S_SPREAD2]),
            r2c,
            rz,
            work,
            j2s,
            delta_prev,
        )
        if events & (EV_ZERO_POSE | EV_BRANCH):
            rom_restart(rst)
        angle = math.degrees(kst[A_ALPHA])
        spread = max(asc[S_SPREAD1], asc[S_SPREAD2])
        rep = rom_step(rcfg, rst, angle, converged, spread < 0.35)  # ~20°
        if rep == rep:
            events |= EV_REP
        out[k, O_ANGLE] = angle
        for i in range(3):
            out[k, O_J1 + i] = est[0, i]
            out[k, O_J2 + i] = kst[A_SIGN] * est[1, i]
        out[k, O_SPREAD] = math.degrees(max(asc[S_SPREAD1], asc[S_SPREAD2]))
        out[k, O_CONVERGED] = 1.0 if converged else 0.0
        out[k, O_STILL] = 1.0 if still else 0.0
        out[k, O_EVENTS] = events
        out[k, O_BIAS] = kst[A_BIAS]
        out[k, O_ROM_MIN] = rst[R_MIN]
        out[k, O_ROM_MAX] = rst[R_MAX]
        out[k, O_REPS] = rst[R_REPS]
        out[k, O_REP_ROM] = rep
        out[k, O_DELTA] = math.degrees(kst[A_DELTA_FULL])
        out[k, O_ZERO_PENDING] = 1.0 if zero_pending(kst) else 0.0
