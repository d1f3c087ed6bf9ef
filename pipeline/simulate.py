"""Synthetic two-IMU knee recordings with ground truth, for tests, the accuracy benchmark and the live demo.

Physics: a kinematic chain (hip → thigh → knee hinge → shank) in the earth frame (ENU, z up) from the
exercise's smooth hip and knee trajectories (:mod:`pipeline.sim.exercises`). Sensor 1 sits on the thigh,
sensor 2 on the shank, each ``sensor_distance_m`` from the knee along its segment with a random lateral
offset (skin surface) and a random (or aligned) mounting orientation. For each output time t the true
orientations R(t) = R_earth_sensor and positions p(t) are evaluated at t and t ± h (h = 0.2 ms):

- gyroscope (sensor frame): ω = log(R(t−h)ᵀ R(t+h)) / 2h, the body rate, error O(h²);
- accelerometer (sensor frame): R(t)ᵀ (p̈ − g) with g = (0, 0, −9.81) m/s², p̈ the central second
  difference, so the centripetal and tangential terms of the lever arms are included (+9.81 up at rest);
- magnetometer: R(t)ᵀ m_earth with m_earth 49 µT, 60° dip (north = +y), optionally disturbed;

then white noise and a constant gyroscope bias per axis are added (noise drawn from ``rng``).

Truth: ``angle_deg`` is the flexion angle θ of the knee model R_thigh_shank = R_y(θ) R_x(a θ) R_z(b θ)
(a, b ≠ 0 only with ``off_axis_deg``); ``j1``/``j2`` are the segment hinge axis (segment +y) in sensor
coordinates, so R1 j1 = R2 j2 holds for an ideal hinge without soft-tissue wobble.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import IO, Literal

import numpy as np
from numpy.typing import NDArray

from pipeline.recording import Recording, Sample
from pipeline.sim import exercises
from pipeline.sim.exercises import Body, Motion, SegmentPoses
from pipeline.sim.profiles import SineSum, smootherstep, window
from pipeline.sim.rotations import exp_so3, log_so3, matrices_to_quats, random_rotation, rot_x, rot_y, rot_z

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Exercise = Literal["walking", "squats", "knee_extension", "free"]

GRAVITY_M_S2 = 9.81
#: Step of the central differences (s): truncation error O(h²) ~1e-5 of the signal, rounding ~1e-7 m/s².
DIFF_STEP_S = 2e-4
#: Duration (s) of a sensor slip (re-mounting), a smooth transition between the two mountings.
SLIP_DURATION_S = 0.3
_DEG = np.pi / 180.0
_Y = np.array([0.0, 1.0, 0.0])
_DEFAULT_DURATION_S = {"walking": 60.0, "free": 60.0}
TRUTH_COLUMNS: tuple[str, ...] = (
    "t", "angle_deg", "j1_x", "j1_y", "j1_z", "j2_x", "j2_y", "j2_z",
    "q1_w", "q1_x", "q1_y", "q1_z", "q2_w", "q2_x", "q2_y", "q2_z",
)  # fmt: skip


class SimParamsError(ValueError):
    """A :class:`SimParams` field with an invalid value; the message names the field and the value."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SimParams:
    """Options of a simulated recording.

    Attributes:
        exercise: "walking" (~1 Hz gait with turns), "squats" (×6, knee 0 → ~90°), "knee_extension"
            (sit down, then ×5 seated extensions ~90° → ~0°), "free" (random smooth motion).
        duration_s: total duration (s); None = the exercise's default (walking/free 60 s, squats and
            knee extensions as long as their repetitions take, about 30 s).
        rate_hz: sample rate (Hz). mag_rate_hz: magnetometer rate (Hz, ≤ rate; None = every row).
        magnetometer: False gives a 6-D recording (mag None).
        mounting: "random" sensor orientations on each segment, or "aligned" (sensor axes = segment
            axes: x forward, y left, z up).
        sensor_distance_m: (thigh, shank) distance of each sensor from the knee along its segment (m).
        lateral_offset_m: radius of the random lateral offset from the bone axis (m).
        gyro_noise_rad_s, gyro_bias_rad_s: white noise std and constant bias std per axis (rad/s).
        acc_noise: accelerometer noise std (m/s²). mag_noise: magnetometer noise std (µT).
        field_ut, field_dip_deg: Earth field norm (µT) and dip (deg, field pointing down at +dip).
        mag_disturbance: a stretch of the motion (about a quarter) where one sensor's field is rotated
            about the vertical and gets a local field that changes norm and dip.
        soft_tissue: band-limited (5-15 Hz) wobble of each sensor on its bone, 1-3° and 0.5-1.5 mm.
        off_axis_deg: ab/adduction and internal/external rotation (deg at 90° flexion) coupled to flexion.
        slip_at_s: time (s) when sensor 2 is re-mounted with a new random orientation (changes j2).
        irregular_dt: jitter timestamps by up to ±30 % of the nominal step.
        stand_still_s: standing straight and still at the start (s).
    """

    exercise: Exercise = "squats"
    duration_s: float | None = None
    rate_hz: float = 100.0
    mag_rate_hz: float | None = None
    magnetometer: bool = True
    mounting: Literal["random", "aligned"] = "random"
    sensor_distance_m: tuple[float, float] = (0.2, 0.2)
    lateral_offset_m: float = 0.07
    gyro_noise_rad_s: float = 0.005
    gyro_bias_rad_s: float = 0.01
    acc_noise: float = 0.05
    mag_noise: float = 0.5
    field_ut: float = 49.0
    field_dip_deg: float = 60.0
    mag_disturbance: bool = False
    soft_tissue: bool = False
    off_axis_deg: float = 0.0
    slip_at_s: float | None = None
    irregular_dt: bool = False
    stand_still_s: float = 2.0

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> SimParamsError:
            return SimParamsError(f"SimParams.{name} {why}, got {getattr(self, name)!r}")

        if self.exercise not in ("walking", "squats", "knee_extension", "free"):
            raise bad("exercise", "must be walking, squats, knee_extension or free")
        if self.mounting not in ("random", "aligned"):
            raise bad("mounting", "must be 'random' or 'aligned'")
        if not self.rate_hz > 0 or not np.isfinite(self.rate_hz):
            raise bad("rate_hz", "must be a positive number")
        if self.mag_rate_hz is not None and not 0 < self.mag_rate_hz <= self.rate_hz:
            raise bad("mag_rate_hz", "must be in (0, rate_hz] or None")
        if self.duration_s is not None and not self.duration_s >= self.stand_still_s + 5.0:
            raise bad("duration_s", "must be at least stand_still_s + 5 s")
        if not self.stand_still_s >= 0:
            raise bad("stand_still_s", "must be >= 0")
        if len(self.sensor_distance_m) != 2 or not all(d > 0 for d in self.sensor_distance_m):
            raise bad("sensor_distance_m", "must be two positive distances (m)")
        for name in ("lateral_offset_m", "gyro_noise_rad_s", "gyro_bias_rad_s", "acc_noise", "mag_noise"):
            if not getattr(self, name) >= 0:
                raise bad(name, "must be >= 0")
        if not self.field_ut > 0:
            raise bad("field_ut", "must be > 0")
        if not 0 <= abs(self.off_axis_deg) <= 20:
            raise bad("off_axis_deg", "must be within ±20 deg")
        if self.slip_at_s is not None and not self.slip_at_s > 0:
            raise bad("slip_at_s", "must be > 0 or None")


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth, one row per recording row.

    Attributes:
        t: (N,) s.
        angle_deg: (N,) knee flexion, deg, 0 = straight, positive flexed.
        j1, j2: (N, 3) unit flexion axis in sensor-1 / sensor-2 coordinates (R1 j1 = R2 j2 in earth for
            an ideal hinge); j2 changes at a slip.
        q1, q2: (N, 4) true q_earth_sensor, wxyz, sign-continuous.
        moving: (N,) True where either sensor rotates faster than 0.05 rad/s or accelerates more
            than 0.1 m/s² (noise-free).
        p1, p2: (N, 3) sensor positions, m, earth frame.
        mag_disturbed: (N, 2) True where sensor 1 / sensor 2 sees a disturbed magnetic field.
    """

    t: FloatArray
    angle_deg: FloatArray
    j1: FloatArray
    j2: FloatArray
    q1: FloatArray
    q2: FloatArray
    moving: BoolArray
    p1: FloatArray
    p2: FloatArray
    mag_disturbed: BoolArray


@dataclass(frozen=True, slots=True)
class Simulation:
    """A simulated recording and its ground truth (same rows)."""

    recording: Recording
    truth: Truth


@dataclass(frozen=True, slots=True)
class _Disturbance:
    sensor: int  # 0 or 1
    start: float
    stop: float
    yaw: float  # rad
    local: FloatArray  # (3,) µT, earth frame

    def weight(self, t: FloatArray) -> FloatArray:
        return window(t, self.start, 1.0, self.stop, 1.0)


@dataclass(frozen=True, slots=True)
class _World:
    """Everything fixed for one simulated person and sensor set (global time, s)."""

    body: Body
    A1: FloatArray  # (3, 3) R_thigh_sensor1
    A2: FloatArray  # (3, 3) R_shank_sensor2 before a slip
    A2_slip: FloatArray | None  # after the slip
    slip_at_s: float | None
    r1: FloatArray  # (3,) m, sensor 1 in thigh frame relative to the knee
    r2: FloatArray
    bias1: FloatArray  # (3,) rad/s
    bias2: FloatArray
    wobble: tuple[tuple[SineSum, ...], ...] | None  # per sensor: 3 rotation (rad) + 3 translation (m)
    m_earth: FloatArray  # (3,) µT

    def mount2(self, t: FloatArray) -> FloatArray:
        """R_shank_sensor2 at global times t, (M, 3, 3)."""
        if self.A2_slip is None or self.slip_at_s is None:
            return np.broadcast_to(self.A2, (*t.shape, 3, 3))
        s = smootherstep((t - self.slip_at_s) / SLIP_DURATION_S)
        return self.A2 @ exp_so3(s[:, None] * log_so3(self.A2.T @ self.A2_slip))


def _make_world(params: SimParams, rng_mount: np.random.Generator, rng_slip: np.random.Generator) -> _World:
    thigh, shank = rng_mount.uniform(0.40, 0.50), rng_mount.uniform(0.38, 0.46)
    sign = rng_mount.choice([-1.0, 1.0], size=2)
    c_ab, c_rot = params.off_axis_deg * _DEG * rng_mount.uniform(0.5, 1.0, 2) * sign

    def knee(theta: FloatArray) -> FloatArray:
        k = theta / (np.pi / 2)
        R = rot_y(theta)
        if c_ab != 0.0 or c_rot != 0.0:
            R = R @ rot_x(c_ab * k) @ rot_z(c_rot * k)
        return R

    if params.mounting == "random":
        A1, A2 = random_rotation(rng_mount), random_rotation(rng_mount)
    else:
        A1, A2 = np.eye(3), np.eye(3)
    a1, a2 = rng_mount.uniform(0.0, 2 * np.pi, 2)
    rho = params.lateral_offset_m
    d1, d2 = params.sensor_distance_m
    r1 = np.array([rho * np.cos(a1), rho * np.sin(a1), d1])
    r2 = np.array([rho * np.cos(a2), rho * np.sin(a2), -d2])
    bias1, bias2 = rng_mount.normal(0.0, params.gyro_bias_rad_s, (2, 3))
    wobble = None
    if params.soft_tissue:
        wobble = tuple(
            tuple(
                [SineSum.random(rng_mount, n=4, f_lo=5.0, f_hi=15.0, peak=rot) for _ in range(3)]
                + [SineSum.random(rng_mount, n=4, f_lo=5.0, f_hi=15.0, peak=tr) for _ in range(3)]
            )
            for rot, tr in zip(
                rng_mount.uniform(1.0, 3.0, 2) * _DEG, rng_mount.uniform(0.5e-3, 1.5e-3, 2), strict=True
            )
        )
    dip = params.field_dip_deg * _DEG
    A2_slip = random_rotation(rng_slip) if params.slip_at_s is not None else None
    return _World(
        body=Body(thigh_m=thigh, shank_m=shank, knee=knee),
        A1=A1,
        A2=A2,
        A2_slip=A2_slip,
        slip_at_s=params.slip_at_s,
        r1=r1,
        r2=r2,
        bias1=bias1,
        bias2=bias2,
        wobble=wobble,
        m_earth=params.field_ut * np.array([0.0, np.cos(dip), -np.sin(dip)]),
    )


def _make_motion(
    params: SimParams,
    world: _World,
    rng: np.random.Generator,
    *,
    heading: float,
    anchor: FloatArray,
    duration_s: float | None,
    live: bool,
) -> Motion:
    body, still = world.body, params.stand_still_s
    if params.exercise in ("walking", "free"):
        build = exercises.walking if params.exercise == "walking" else exercises.free
        dur = duration_s if duration_s is not None else _DEFAULT_DURATION_S[params.exercise]
        return build(rng, body, duration_s=dur, stand_still_s=still, heading=heading, anchor=anchor)
    if params.exercise == "squats":
        return exercises.squats(
            rng, body, duration_s=duration_s, stand_still_s=still, heading=heading, anchor=anchor
        )
    return exercises.knee_extension(
        rng,
        body,
        duration_s=duration_s,
        stand_still_s=still,
        heading=heading,
        anchor=anchor,
        end_standing=live,
    )


def _make_disturbance(params: SimParams, motion: Motion, rng: np.random.Generator) -> _Disturbance | None:
    if not (params.mag_disturbance and params.magnetometer):
        return None
    active = motion.duration_s - params.stand_still_s
    length = max(3.0, 0.25 * active)
    start = params.stand_still_s + rng.uniform(0.1, 0.9) * max(active - length, 0.0)
    local = rng.normal(size=3)
    local *= rng.uniform(10.0, 20.0) / np.linalg.norm(local)
    return _Disturbance(
        sensor=int(rng.integers(0, 2)),
        start=start,
        stop=start + length,
        yaw=float(rng.choice([-1.0, 1.0]) * rng.uniform(30.0, 60.0) * _DEG),
        local=local,
    )


def _sensor_poses(
    world: _World, motion: Motion, t_global: FloatArray, t_start: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, SegmentPoses, FloatArray]:
    """R_earth_sensor (M, 3, 3) and positions (M, 3) m of both sensors, segment poses, mount of sensor 2."""
    seg = motion.poses(t_global - t_start)
    A2 = world.mount2(t_global)
    R1 = seg.R_thigh @ world.A1
    R2 = seg.R_shank @ A2
    off1 = np.broadcast_to(world.r1, (t_global.shape[0], 3))
    off2 = np.broadcast_to(world.r2, (t_global.shape[0], 3))
    if world.wobble is not None:
        (w1, w2), act = world.wobble, seg.activity[:, None]
        rv1 = act * np.stack([s(t_global) for s in w1[:3]], -1)
        rv2 = act * np.stack([s(t_global) for s in w2[:3]], -1)
        R1 = R1 @ exp_so3(rv1)
        R2 = R2 @ exp_so3(rv2)
        off1 = off1 + act * np.stack([s(t_global) for s in w1[3:]], -1)
        off2 = off2 + act * np.stack([s(t_global) for s in w2[3:]], -1)
    p1 = seg.p_knee + np.einsum("mij,mj->mi", seg.R_thigh, off1)
    p2 = seg.p_knee + np.einsum("mij,mj->mi", seg.R_shank, off2)
    return R1, R2, p1, p2, seg, A2


def _measure(
    world: _World,
    motion: Motion,
    t: FloatArray,
    t_start: float,
    disturbance: _Disturbance | None,
) -> tuple[dict[str, FloatArray], Truth]:
    """Noise-free sensor signals and the truth at global times t (N,), of a motion starting at t_start."""
    n = t.shape[0]
    h = DIFF_STEP_S
    R1, R2, p1, p2, seg, A2 = _sensor_poses(world, motion, np.concatenate((t - h, t, t + h)), t_start)
    signals: dict[str, FloatArray] = {}
    truth_q: list[FloatArray] = []
    moving = np.zeros(n, dtype=bool)
    mag_disturbed = np.zeros((n, 2), dtype=bool)
    for k, (R, p) in enumerate(((R1, p1), (R2, p2))):
        Rm, R0, Rp = R[:n], R[n : 2 * n], R[2 * n :]
        gyr = log_so3(np.swapaxes(Rm, -1, -2) @ Rp) / (2.0 * h)
        p_dd = (p[2 * n :] - 2.0 * p[n : 2 * n] + p[:n]) / (h * h)
        R0T = np.swapaxes(R0, -1, -2)
        acc = np.einsum("mij,mj->mi", R0T, p_dd + np.array([0.0, 0.0, GRAVITY_M_S2]))
        m_earth = np.broadcast_to(world.m_earth, (n, 3))
        if disturbance is not None and disturbance.sensor == k:
            wgt = disturbance.weight(t - t_start)
            m_earth = np.einsum("mij,j->mi", rot_z(wgt * disturbance.yaw), world.m_earth)
            m_earth = m_earth + wgt[:, None] * disturbance.local
            mag_disturbed[:, k] = wgt > 0.0
        signals[f"gyr{k + 1}"] = gyr
        signals[f"acc{k + 1}"] = acc
        signals[f"mag{k + 1}"] = np.einsum("mij,mj->mi", R0T, m_earth)
        truth_q.append(matrices_to_quats(R0))
        moving |= (np.linalg.norm(gyr, axis=1) > 0.05) | (np.linalg.norm(p_dd, axis=1) > 0.1)
    j2 = np.einsum("mji,j->mi", A2[n : 2 * n], _Y)
    truth = Truth(
        t=t.copy(),
        angle_deg=np.rad2deg(seg.theta[n : 2 * n]),
        j1=np.broadcast_to(world.A1.T @ _Y, (n, 3)).copy(),
        j2=j2,
        q1=truth_q[0],
        q2=truth_q[1],
        moving=moving,
        p1=p1[n : 2 * n].copy(),
        p2=p2[n : 2 * n].copy(),
        mag_disturbed=mag_disturbed,
    )
    return signals, truth


def _sample_times(params: SimParams, k0: int, n: int, rng: np.random.Generator) -> FloatArray:
    k = np.arange(k0, k0 + n, dtype=np.float64)
    if params.irregular_dt:
        k = k + rng.uniform(-0.3, 0.3, n)
    return k / params.rate_hz


def _mag_rows(params: SimParams, t: FloatArray, t_prev: float | None) -> BoolArray:
    """Rows carrying a new magnetometer sample (all rows when mag_rate_hz is None)."""
    if params.mag_rate_hz is None:
        return np.ones(t.shape[0], dtype=bool)
    tick = np.floor(t * params.mag_rate_hz + 1e-9)
    prev = np.concatenate(
        ([-np.inf if t_prev is None else np.floor(t_prev * params.mag_rate_hz + 1e-9)], tick[:-1])
    )
    return np.asarray(tick > prev, dtype=bool)


def _add_noise(
    params: SimParams,
    world: _World,
    signals: dict[str, FloatArray],
    mag_rows: BoolArray,
    rng: np.random.Generator,
) -> Recording:
    n = mag_rows.shape[0]

    def noisy(x: FloatArray, std: float, bias: FloatArray | None = None) -> FloatArray:
        out = x + rng.normal(0.0, 1.0, (n, 3)) * std
        return out + bias if bias is not None else out

    gyr1 = noisy(signals["gyr1"], params.gyro_noise_rad_s, world.bias1)
    acc1 = noisy(signals["acc1"], params.acc_noise)
    gyr2 = noisy(signals["gyr2"], params.gyro_noise_rad_s, world.bias2)
    acc2 = noisy(signals["acc2"], params.acc_noise)
    mag1 = mag2 = None
    if params.magnetometer:
        mag1 = noisy(signals["mag1"], params.mag_noise)
        mag2 = noisy(signals["mag2"], params.mag_noise)
        mag1[~mag_rows] = np.nan
        mag2[~mag_rows] = np.nan
    return Recording(t=signals["t"], gyr1=gyr1, acc1=acc1, gyr2=gyr2, acc2=acc2, mag1=mag1, mag2=mag2)


@dataclass(slots=True)
class _Streams:
    """Independent random streams, so that e.g. a slip changes nothing but sensor 2's mounting."""

    motion: np.random.Generator
    mount: np.random.Generator
    slip: np.random.Generator
    disturbance: np.random.Generator
    times: np.random.Generator
    noise: np.random.Generator

    @staticmethod
    def spawn(rng: np.random.Generator) -> _Streams:
        return _Streams(*rng.spawn(6))


def simulate(params: SimParams, rng: np.random.Generator) -> Simulation:
    """Simulate one recording (see the module docstring for the physics).

    Args:
        params: options. rng: the only source of randomness (the same seed gives the same result).

    Returns:
        The recording (t (N,) s; gyr (N, 3) rad/s; acc (N, 3) m/s²; mag (N, 3) µT or None, NaN rows
        between magnetometer samples) and its truth.
    """
    streams = _Streams.spawn(rng)
    world = _make_world(params, streams.mount, streams.slip)
    motion = _make_motion(
        params, world, streams.motion, heading=float(streams.motion.uniform(-np.pi, np.pi)),
        anchor=np.zeros(3), duration_s=params.duration_s, live=False,
    )  # fmt: skip
    n = int(np.floor(motion.duration_s * params.rate_hz)) + 1
    t = _sample_times(params, 0, n, streams.times)
    t -= t[0]
    disturbance = _make_disturbance(params, motion, streams.disturbance)
    signals, truth = _measure(world, motion, t, 0.0, disturbance)
    signals["t"] = t
    recording = _add_noise(params, world, signals, _mag_rows(params, t, None), streams.noise)
    return Simulation(recording=recording, truth=truth)


def write_truth_csv(truth: Truth, dest: str | Path | IO[str]) -> None:
    """Write the truth as CSV: ``TRUTH_COLUMNS`` (t, angle_deg, j1, j2, q1, q2), full-precision floats."""
    table = np.column_stack([truth.t, truth.angle_deg, truth.j1, truth.j2, truth.q1, truth.q2])
    body = "\n".join(",".join(map(repr, row)) for row in table.tolist())
    text = ",".join(TRUTH_COLUMNS) + "\n" + body + "\n"
    if isinstance(dest, str | Path):
        with Path(dest).open("w", encoding="utf-8", newline="") as f:
            f.write(text)
    else:
        dest.write(text)


def read_truth_csv(source: str | Path) -> FloatArray:
    """The table written by :func:`write_truth_csv`, (N, 16), columns ``TRUTH_COLUMNS``."""
    with Path(source).open(encoding="utf-8", newline="") as f:
        header = next(csv.reader(f))
        if tuple(header) != TRUTH_COLUMNS:
            raise ValueError(f"truth CSV header must be {','.join(TRUTH_COLUMNS)}, got {','.join(header)}")
        return np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)


@dataclass(slots=True)
class _Episode:
    motion: Motion
    start: float
    disturbance: _Disturbance | None


@dataclass(slots=True)
class LiveSimulator:
    """An endless simulated stream for the live demo: the exercise repeats, same person and sensors.

    Each episode is one exercise run (as :func:`simulate` makes it, knee extensions end standing up) that
    starts and ends at rest in the standing pose, so consecutive episodes join smoothly; walking
    continues from where the previous episode stopped. A slip (``slip_at_s``) happens once, at that
    global time. Rows are at k / rate_hz (jittered with ``irregular_dt``).

    Usage::

        live = LiveSimulator(SimParams(exercise="walking"), rng=np.random.default_rng(0))
        samples = live.next_block(10)       # list[Sample]
        block = live.next_simulation(100)    # the next 100 rows as a Simulation, with truth
    """

    params: SimParams = field(default_factory=SimParams)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng())
    _streams: _Streams = field(init=False)
    _world: _World = field(init=False)
    _episodes: list[_Episode] = field(init=False, default_factory=list)
    _k: int = field(init=False, default=0)
    _t_prev: float | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self._streams = _Streams.spawn(self.rng)
        self._world = _make_world(self.params, self._streams.mount, self._streams.slip)
        self._episodes = []
        self._new_episode(0.0, float(self._streams.motion.uniform(-np.pi, np.pi)), np.zeros(3))

    def _new_episode(self, start: float, heading: float, anchor: FloatArray) -> None:
        motion = _make_motion(
            self.params, self._world, self._streams.motion, heading=heading, anchor=anchor,
            duration_s=self.params.duration_s, live=True,
        )  # fmt: skip
        self._episodes.append(
            _Episode(motion, start, _make_disturbance(self.params, motion, self._streams.disturbance))
        )

    def next_simulation(self, n: int) -> Simulation:
        """The next ``n`` rows (n ≥ 1) with their truth."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        t = _sample_times(self.params, self._k, n, self._streams.times)
        while t[-1] >= self._episodes[-1].start + self._episodes[-1].motion.duration_s:
            last = self._episodes[-1]
            self._new_episode(
                last.start + last.motion.duration_s, last.motion.end_heading, last.motion.end_anchor
            )
        starts = np.array([e.start for e in self._episodes])
        which = np.searchsorted(starts, t, side="right") - 1
        parts: list[tuple[dict[str, FloatArray], Truth]] = []
        for e in np.unique(which):
            ep = self._episodes[int(e)]
            parts.append(_measure(self._world, ep.motion, t[which == e], ep.start, ep.disturbance))
        signals = {key: np.concatenate([p[0][key] for p in parts]) for key in parts[0][0]}
        signals["t"] = t
        truth = Truth(
            **{f.name: np.concatenate([getattr(p[1], f.name) for p in parts]) for f in fields(Truth)}
        )
        recording = _add_noise(
            self.params, self._world, signals, _mag_rows(self.params, t, self._t_prev), self._streams.noise
        )
        self._k += n
        self._t_prev = float(t[-1])
        # keep only the episodes still needed
        del self._episodes[: max(0, int(which[-1]))]
        return Simulation(recording=recording, truth=truth)

    def next_block(self, n: int) -> list[Sample]:
        """The next ``n`` samples (rows without a new magnetometer reading have mag None)."""
        rec = self.next_simulation(n).recording
        return [rec.sample(k) for k in range(len(rec))]

    def __iter__(self) -> Iterator[Sample]:
        while True:
            yield from self.next_block(100)
