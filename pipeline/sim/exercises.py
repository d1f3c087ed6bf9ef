"""Exercise motions: smooth thigh/shank orientation, knee position and flexion as functions of time.

Segment frames (anatomical, right leg): x forward, y left (the ideal knee hinge axis), z up along the
segment (from the distal to the proximal joint). Standing straight, both segment frames equal the
heading frame ``rot_z(heading)``. Knee flexion θ rotates the shank about the thigh's +y
(``R_thigh_shank = rot_y(θ)`` for an ideal hinge), which moves the ankle backwards; hip flexion rotates
the thigh about −y (the knee moves forwards).

Each builder returns a :class:`Motion` starting at rest, standing straight with the ankle at ``anchor``
(earth, m) and facing ``heading`` (rad, about z), still for ``stand_still_s``, and ending at rest.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import CubicSpline

from pipeline.sim.profiles import KnotProfile, PeriodicCurve, SineSum, window
from pipeline.sim.rotations import rot_x, rot_y, rot_z

FloatArray = NDArray[np.float64]
#: θ (M,) rad → R_thigh_shank (M, 3, 3)
KneeRotation = Callable[[FloatArray], FloatArray]

_DEG = np.pi / 180.0


@dataclass(frozen=True, slots=True)
class SegmentPoses:
    """Segment kinematics at M times.

    Attributes:
        R_thigh, R_shank: (M, 3, 3) R_earth_segment.
        p_knee: (M, 3) m, earth frame.
        theta: (M,) rad, knee flexion (0 = straight, positive flexed).
        activity: (M,) in [0, 1], 0 at rest (scales the soft-tissue wobble).
    """

    R_thigh: FloatArray
    R_shank: FloatArray
    p_knee: FloatArray
    theta: FloatArray
    activity: FloatArray


@dataclass(frozen=True, slots=True)
class Motion:
    """An exercise of ``duration_s`` seconds; ``poses(t)`` for any local times t (s, 0 = start).

    Attributes:
        end_heading: heading (rad) of the final standing pose; end_anchor: (3,) its ankle position.
        foot_contacts: (K,) local times (s) of this leg's heel strikes (walking; empty otherwise).
    """

    duration_s: float
    poses: Callable[[FloatArray], SegmentPoses]
    end_heading: float
    end_anchor: FloatArray
    foot_contacts: FloatArray = field(default_factory=lambda: np.empty(0))


@dataclass(frozen=True, slots=True)
class Body:
    """Segment lengths (m) and the knee model shared by every exercise of one simulated person."""

    thigh_m: float
    shank_m: float
    knee: KneeRotation


def _col(R: FloatArray, k: int) -> FloatArray:
    return R[..., :, k]


def _rep_knots(
    rng: np.random.Generator,
    *,
    start: float,
    stop: float,
    n_max: int,
    rest_value: float,
    peak: tuple[float, float],
    go: tuple[float, float],
    hold: tuple[float, float],
    back: tuple[float, float],
    rest: tuple[float, float],
) -> tuple[list[float], list[float], float]:
    """Knots of up to ``n_max`` repetitions rest → peak → hold → rest, all ending before ``stop``."""
    times: list[float] = []
    values: list[float] = []
    t = start
    for _ in range(n_max):
        d_go, d_hold, d_back, d_rest = (rng.uniform(*r) for r in (go, hold, back, rest))
        if t + d_go + d_hold + d_back > stop:
            break
        p = rng.uniform(*peak)
        times += [t, t + d_go, t + d_go + d_hold, t + d_go + d_hold + d_back]
        values += [rest_value, p, p, rest_value]
        t += d_go + d_hold + d_back + d_rest
    return times, values, t


def walking(
    rng: np.random.Generator,
    body: Body,
    *,
    duration_s: float,
    stand_still_s: float,
    heading: float,
    anchor: FloatArray,
) -> Motion:
    """Level walking at ~1 Hz stride (knee 0-60°, hip ±25°) with pelvis motion and a few turns."""
    t0, rise, fall = stand_still_s, 1.5, 1.5
    stop = duration_s - 1.0
    stride_hz = rng.uniform(0.9, 1.05)
    gain = rng.uniform(0.9, 1.1)
    knee_curve = PeriodicCurve.through(
        [0.0, 0.12, 0.4, 0.6, 0.72, 0.86], np.array([4, 18, 4, 38, 60, 25]) * gain
    )
    hip_curve = PeriodicCurve.through([0.0, 0.25, 0.5, 0.65, 0.86], [22, 5, -17, -5, 26])
    abd = SineSum(np.array([4.0]), np.array([stride_hz]), np.array([rng.uniform(0, 2 * np.pi)]))
    rot = SineSum(np.array([4.0]), np.array([stride_hz]), np.array([rng.uniform(0, 2 * np.pi)]))
    speed = rng.uniform(1.0, 1.4)
    # turns of 60-180° while walking, each over ~3 s
    turn_t, turn_v = [0.0], [heading]
    t = t0 + rise + rng.uniform(5.0, 9.0)
    while t + 4.0 < stop - fall:
        dur = rng.uniform(2.5, 3.5)
        turn_t += [t, t + dur]
        turn_v += [turn_v[-1], turn_v[-1] + rng.choice([-1.0, 1.0]) * rng.uniform(60, 180) * _DEG]
        t += dur + rng.uniform(8.0, 14.0)
    path_heading = KnotProfile(np.array(turn_t), np.array(turn_v)) if len(turn_t) > 1 else None

    def act(tt: FloatArray) -> FloatArray:
        return window(tt, t0, rise, stop, fall)

    def psi_path(tt: FloatArray) -> FloatArray:
        return path_heading(tt) if path_heading is not None else np.full(tt.shape, heading)

    grid = np.arange(-0.5, duration_s + 2.0, 0.005)
    vel = speed * act(grid)[:, None] * np.stack((np.cos(psi_path(grid)), np.sin(psi_path(grid))), -1)
    xy = cumulative_trapezoid(vel, grid, axis=0, initial=0.0)
    xy -= xy[np.searchsorted(grid, 0.0)]
    path = CubicSpline(grid, xy + anchor[:2], axis=0)
    standing = body.thigh_m + body.shank_m

    def poses(tt: FloatArray) -> SegmentPoses:
        w = act(tt)
        phase = stride_hz * (tt - t0)
        psi = psi_path(tt)
        pelvis = w * 5.0 * _DEG * np.sin(2 * np.pi * phase)
        R_thigh = (
            rot_z(psi + pelvis)
            @ rot_y(-w * hip_curve(phase) * _DEG)
            @ rot_x(w * abd(phase / stride_hz) * _DEG)
            @ rot_z(w * rot(phase / stride_hz) * _DEG)
        )
        theta = w * knee_curve(phase) * _DEG
        R_shank = R_thigh @ body.knee(theta)
        left = np.stack((-np.sin(psi), np.cos(psi), np.zeros_like(psi)), -1)
        p_hip = np.concatenate(
            (path(tt), (anchor[2] + standing - w * (0.03 + 0.02 * np.cos(4 * np.pi * phase)))[:, None]), -1
        )
        p_hip = p_hip + (w * 0.025 * np.sin(2 * np.pi * phase))[:, None] * left
        p_knee = p_hip - body.thigh_m * _col(R_thigh, 2)
        return SegmentPoses(R_thigh, R_shank, p_knee, theta, w)

    end = np.array([duration_s])
    end_anchor = np.array([*path(end)[0], anchor[2]])
    # heel strike at each stride's phase 0 (knee ~4°), while the gait is fully under way
    contacts = t0 + np.arange(0.0, stride_hz * duration_s + 1.0) / stride_hz
    contacts = contacts[(contacts < duration_s) & (act(contacts) > 0.99)]
    return Motion(duration_s, poses, float(psi_path(end)[0]), end_anchor, contacts)


def squats(
    rng: np.random.Generator,
    body: Body,
    *,
    duration_s: float | None,
    stand_still_s: float,
    heading: float,
    anchor: FloatArray,
    reps: int = 6,
) -> Motion:
    """Squats with the foot fixed: knee 0 → ~90° (80-100° per rep), hip flexion and hip descent coupled."""
    t0 = stand_still_s
    stop = np.inf if duration_s is None else duration_s - 1.0
    times, values, t_end = _rep_knots(
        rng, start=t0, stop=stop, n_max=reps, rest_value=0.0, peak=(80 * _DEG, 100 * _DEG),
        go=(1.1, 1.5), hold=(0.2, 0.5), back=(1.1, 1.5), rest=(0.8, 1.3),
    )  # fmt: skip
    duration = duration_s if duration_s is not None else t_end + 1.0
    knee = KnotProfile(np.array([0.0, *times]), np.array([0.0, *values]))
    sway_psi = SineSum.random(rng, n=3, f_lo=0.1, f_hi=0.4, peak=4 * _DEG)
    sway_roll = SineSum.random(rng, n=3, f_lo=0.1, f_hi=0.4, peak=2 * _DEG)
    last = times[-1] if times else t0

    def poses(tt: FloatArray) -> SegmentPoses:
        w = window(tt, t0, 1.0, last + 1.0, 1.0)
        theta = knee(tt)
        R_shank = rot_z(heading + w * sway_psi(tt)) @ rot_x(w * sway_roll(tt)) @ rot_y(0.4 * theta)
        R_thigh = R_shank @ np.swapaxes(body.knee(theta), -1, -2)
        p_knee = anchor + body.shank_m * _col(R_shank, 2)
        return SegmentPoses(R_thigh, R_shank, p_knee, theta, w)

    return Motion(duration, poses, heading, anchor.copy())


def knee_extension(
    rng: np.random.Generator,
    body: Body,
    *,
    duration_s: float | None,
    stand_still_s: float,
    heading: float,
    anchor: FloatArray,
    reps: int = 5,
    end_standing: bool = False,
) -> Motion:
    """Sit down, then seated knee extensions (~90° → ~0°, thigh about horizontal and nearly still)."""
    t0, sit = stand_still_s, 2.5
    seat_deg = rng.uniform(85.0, 95.0)
    seated_at = t0 + sit + 1.0
    tail = sit + 1.0 if end_standing else 0.0
    stop = np.inf if duration_s is None else duration_s - 1.0 - tail
    times, values, _ = _rep_knots(
        rng, start=seated_at, stop=stop, n_max=reps, rest_value=seat_deg * _DEG, peak=(0.0, 8 * _DEG),
        go=(1.3, 1.7), hold=(0.8, 1.2), back=(1.3, 1.7), rest=(1.2, 1.8),
    )  # fmt: skip
    last = times[-1] if times else seated_at
    stand_up = last + 1.0
    knots_t = [0.0, t0, t0 + sit, *times]
    knots_v = [0.0, 0.0, seat_deg * _DEG, *values]
    seat_t, seat_v = [0.0, t0, t0 + sit], [0.0, 0.0, 1.0]
    if end_standing:
        knots_t += [stand_up, stand_up + sit]
        knots_v += [seat_deg * _DEG, 0.0]
        seat_t += [stand_up, stand_up + sit]
        seat_v += [1.0, 0.0]
    end = stand_up + sit + 1.0 if end_standing else last + 2.0
    duration = duration_s if duration_s is not None else end
    knee = KnotProfile(np.array(knots_t), np.array(knots_v))
    seated = KnotProfile(np.array(seat_t), np.array(seat_v))
    sway = SineSum.random(rng, n=3, f_lo=0.1, f_hi=0.5, peak=1.0 * _DEG)
    sway_psi = SineSum.random(rng, n=3, f_lo=0.05, f_hi=0.3, peak=2.0 * _DEG)
    hip_rise = rng.uniform(2.0, 5.0) * _DEG  # the thigh lifts a little as the knee extends
    H = rot_z(heading)
    hip_stand = anchor + np.array([0.0, 0.0, body.thigh_m + body.shank_m])
    hip_seat = anchor + H @ np.array([-body.thigh_m, 0.0, body.shank_m])

    def poses(tt: FloatArray) -> SegmentPoses:
        s = seated(tt)
        theta = knee(tt)
        ext = np.clip(1.0 - theta / (seat_deg * _DEG), 0.0, 1.0)
        hip = s * (90 * _DEG + hip_rise * ext + sway(tt))
        R_thigh = rot_z(heading + s * sway_psi(tt)) @ rot_y(-hip)
        R_shank = R_thigh @ body.knee(theta)
        p_hip = (1.0 - s)[:, None] * hip_stand + s[:, None] * hip_seat
        p_knee = p_hip - body.thigh_m * _col(R_thigh, 2)
        return SegmentPoses(R_thigh, R_shank, p_knee, theta, s)

    return Motion(duration, poses, heading, anchor.copy())


def free(
    rng: np.random.Generator,
    body: Body,
    *,
    duration_s: float,
    stand_still_s: float,
    heading: float,
    anchor: FloatArray,
) -> Motion:
    """Random smooth flexion (0-110°) plus random smooth whole-leg rotation and translation."""
    t0, rise = stand_still_s, 2.0
    stop = duration_s - 1.0
    flex = SineSum.random(rng, n=4, f_lo=0.05, f_hi=0.6, peak=55 * _DEG)
    psi = SineSum.random(rng, n=3, f_lo=0.02, f_hi=0.15, peak=180 * _DEG)
    hip = SineSum.random(rng, n=4, f_lo=0.05, f_hi=0.5, peak=40 * _DEG)
    abd = SineSum.random(rng, n=3, f_lo=0.05, f_hi=0.5, peak=20 * _DEG)
    rot = SineSum.random(rng, n=3, f_lo=0.05, f_hi=0.5, peak=20 * _DEG)
    moves = [SineSum.random(rng, n=3, f_lo=0.05, f_hi=0.4, peak=0.3) for _ in range(3)]
    hip_stand = anchor + np.array([0.0, 0.0, body.thigh_m + body.shank_m])

    def poses(tt: FloatArray) -> SegmentPoses:
        w = window(tt, t0, rise, stop, rise)
        theta = w * (55 * _DEG + flex(tt))
        R_thigh = (
            rot_z(heading + w * psi(tt))
            @ rot_y(-w * (30 * _DEG + hip(tt)))
            @ rot_x(w * abd(tt))
            @ rot_z(w * rot(tt))
        )
        R_shank = R_thigh @ body.knee(theta)
        p_hip = hip_stand + w[:, None] * np.stack([m(tt) for m in moves], -1)
        p_knee = p_hip - body.thigh_m * _col(R_thigh, 2)
        return SegmentPoses(R_thigh, R_shank, p_knee, theta, w)

    return Motion(duration_s, poses, heading, anchor.copy())
