"""Sensor physics of the simulator: mounting, soft tissue, gyroscope/accelerometer/magnetometer, noise.

For each output time t the true orientations R(t) = R_earth_sensor and positions p(t) are evaluated at
t, at t ± h (h = ``DIFF_STEP_S``) and at the previous sample time t⁻:
- gyroscope ω = log(R(t⁻)ᵀ R(t)) / (t − t⁻), the mean body rate over the interval the sample closes
  (sensor frame). That is what a real gyroscope's integrating, decimating output delivers and what the
  orientation filters assume; an instantaneous ω(t) makes every filter lead by half a sample (2° of
  knee angle in walking at 40 Hz);
- accelerometer R(t)ᵀ (p̈ − g), g = (0, 0, −9.81) m/s², p̈ the central second difference (so lever-arm
  centripetal and tangential terms are included);
- magnetometer R(t)ᵀ m_earth (+ disturbance).

Heel strikes (``SimParams.heel_strike_g``) compress the soft tissue under each sensor for ~20 ms: a
Gaussian displacement along the segment plus a small rotation about a random axis, part of the true
motion (so the accelerometer reads the shock through p̈, and the truth orientation includes the jolt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.recording import Recording
from pipeline.sim.exercises import Body, Motion, SegmentPoses
from pipeline.sim.params import SimParams
from pipeline.sim.profiles import SineSum, smootherstep, window
from pipeline.sim.rotations import exp_so3, log_so3, matrices_to_quats, random_rotation, rot_x, rot_y, rot_z

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

GRAVITY_M_S2 = 9.81
#: Step of the central differences (s): truncation error O(h²) ~1e-5 of the signal, rounding ~1e-7 m/s².
DIFF_STEP_S = 2e-4
#: Width (s) of a heel strike's tissue compression (Gaussian σ): the shock lasts about 2σ.
IMPACT_SIGMA_S = 0.010
#: Rotation (rad) of the shank sensor per g of heel-strike shock; the thigh's shock and jolt are a third.
IMPACT_ROT_RAD_PER_G = 0.15 * np.pi / 180.0
#: Duration (s) of a sensor slip (re-mounting), a smooth transition between the two mountings.
SLIP_DURATION_S = 0.3
#: Segment rate (rad/s) from which the soft tissue wobbles at its full amplitude; slower, less.
TISSUE_FULL_RATE_RAD_S = 30.0 * np.pi / 180.0
#: Share of the full wobble left in a held pose (a squat's hold, a seated rest, standing).
TISSUE_REST_SHARE = 0.1
#: Window (s, relative to each time) over which the segments' rates drive the wobble: it starts with
#: the motion and dies out over half a second after the segment stops.
TISSUE_WINDOW_S = (-0.5, 0.1)
_TISSUE_STEPS = 6
_DEG = np.pi / 180.0
_Y = np.array([0.0, 1.0, 0.0])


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
class Disturbance:
    sensor: int  # 0 or 1
    start: float
    stop: float
    yaw: float  # rad
    local: FloatArray  # (3,) µT, earth frame

    def weight(self, t: FloatArray) -> FloatArray:
        return window(t, self.start, 1.0, self.stop, 1.0)


@dataclass(frozen=True, slots=True)
class World:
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
    wobble: tuple[tuple[SineSum | _Sum2, ...], ...] | None  # per sensor: 3 rotation (rad) + 3 translation (m)
    m_earth: FloatArray  # (3,) µT
    m_earth2: FloatArray  # (3,) µT, the field sensor 2 sees (turned by SimParams.mag_heading_offset_deg)
    impact_g: float = 0.0  # heel-strike shock at the shank (g); the thigh gets a third
    impact_axes: FloatArray | None = None  # (2, 3) unit rotation axis of each sensor's jolt (sensor frame)

    def mount2(self, t: FloatArray) -> FloatArray:
        """R_shank_sensor2 at global times t, (M, 3, 3)."""
        if self.A2_slip is None or self.slip_at_s is None:
            return np.broadcast_to(self.A2, (*t.shape, 3, 3))
        s = smootherstep((t - self.slip_at_s) / SLIP_DURATION_S)
        return self.A2 @ exp_so3(s[:, None] * log_so3(self.A2.T @ self.A2_slip))


class _Sum2:
    """Sum of two tone sets, callable like a SineSum."""

    def __init__(self, a: SineSum, b: SineSum) -> None:
        self.a, self.b = a, b

    def __call__(self, t: FloatArray) -> FloatArray:
        return self.a(t) + self.b(t)


def make_world(params: SimParams, rng_mount: np.random.Generator, rng_slip: np.random.Generator) -> World:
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
        # Soft-tissue artefact as measured on thigh and shank (Leardini et al. 2005, doi:10.1016/
        # j.gaitpost.2004.05.002): mostly at the movement's own frequencies (here 0.5-3 Hz, 1-3° and
        # 2-6 mm), plus a small skin vibration after impacts (5-15 Hz, 0.2-0.4° and 0.3 mm). A
        # continuous 1-3° at 5-15 Hz would add ~100°/s of non-hinge rate, far beyond real wobble.
        def tones(rot: float, tr: float) -> tuple[SineSum | _Sum2, ...]:
            slow_rot = [SineSum.random(rng_mount, n=4, f_lo=0.5, f_hi=3.0, peak=rot) for _ in range(3)]
            fast_rot = [
                SineSum.random(rng_mount, n=3, f_lo=5.0, f_hi=15.0, peak=rot * 0.13) for _ in range(3)
            ]
            slow_tr = [SineSum.random(rng_mount, n=4, f_lo=0.5, f_hi=3.0, peak=tr) for _ in range(3)]
            fast_tr = [SineSum.random(rng_mount, n=3, f_lo=5.0, f_hi=15.0, peak=3e-4) for _ in range(3)]
            return tuple(
                [_Sum2(a, b) for a, b in zip(slow_rot, fast_rot, strict=True)]
                + [_Sum2(a, b) for a, b in zip(slow_tr, fast_tr, strict=True)]
            )

        wobble = tuple(
            tones(rot, tr)
            for rot, tr in zip(
                rng_mount.uniform(1.0, 3.0, 2) * _DEG, rng_mount.uniform(2e-3, 6e-3, 2), strict=True
            )
        )
    A2_slip = random_rotation(rng_slip) if params.slip_at_s is not None else None
    impact_axes = None
    if params.heel_strike_g > 0:  # drawn last: recordings without impacts keep every other draw
        impact_axes = rng_mount.normal(size=(2, 3))
        impact_axes /= np.linalg.norm(impact_axes, axis=1, keepdims=True)
    return World(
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
        m_earth=params.field_ut * field_direction(params),
        m_earth2=rot_z(params.mag_heading_offset_deg * _DEG) @ (params.field_ut * field_direction(params)),
        impact_g=params.heel_strike_g,
        impact_axes=impact_axes,
    )


def field_direction(params: SimParams) -> FloatArray:
    """Unit Earth-field direction (earth frame, north = +y, pointing down by the dip), (3,)."""
    dip = params.field_dip_deg * _DEG
    return np.array([0.0, np.cos(dip), -np.sin(dip)])


def make_disturbance(params: SimParams, motion: Motion, rng: np.random.Generator) -> Disturbance | None:
    if not (params.mag_disturbance and params.magnetometer):
        return None
    active = motion.duration_s - params.stand_still_s
    length = max(3.0, 0.25 * active)
    start = params.stand_still_s + rng.uniform(0.1, 0.9) * max(active - length, 0.0)
    # local field: ±5-10 µT along the Earth field (norm) and ±5-10 µT across it in its vertical plane (dip)
    m_hat = field_direction(params)
    across = np.cross(np.cross(m_hat, np.array([0.0, 0.0, 1.0])), m_hat)
    along_ut, across_ut = rng.choice([-1.0, 1.0], 2) * rng.uniform(5.0, 10.0, 2)
    local = along_ut * m_hat + across_ut * across / np.linalg.norm(across)
    return Disturbance(
        sensor=int(rng.integers(0, 2)),
        start=start,
        stop=start + length,
        yaw=float(rng.choice([-1.0, 1.0]) * rng.uniform(30.0, 60.0) * _DEG),
        local=local,
    )


def sensor_poses(
    world: World, motion: Motion, t_global: FloatArray, t_start: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, SegmentPoses, FloatArray]:
    """R_earth_sensor (M, 3, 3) and positions (M, 3) m of both sensors, segment poses, mount of sensor 2."""
    seg = motion.poses(t_global - t_start)
    A2 = world.mount2(t_global)
    R1 = seg.R_thigh @ world.A1
    R2 = seg.R_shank @ A2
    off1 = np.broadcast_to(world.r1, (t_global.shape[0], 3))
    off2 = np.broadcast_to(world.r2, (t_global.shape[0], 3))
    if world.wobble is not None:
        (w1, w2), act = world.wobble, tissue_envelope(motion, t_global - t_start, seg.activity)[:, None]
        rv1 = act * np.stack([s(t_global) for s in w1[:3]], -1)
        rv2 = act * np.stack([s(t_global) for s in w2[:3]], -1)
        R1 = R1 @ exp_so3(rv1)
        R2 = R2 @ exp_so3(rv2)
        off1 = off1 + act * np.stack([s(t_global) for s in w1[3:]], -1)
        off2 = off2 + act * np.stack([s(t_global) for s in w2[3:]], -1)
    if world.impact_axes is not None and motion.foot_contacts.size:
        # Σ over heel strikes of a unit Gaussian bump; the compression x(t) = −X·bump has p̈ = +g·impact_g
        # along the segment (up) at each strike
        tau = (t_global - t_start)[:, None] - motion.foot_contacts[None, :]
        bump = np.exp(-0.5 * (tau / IMPACT_SIGMA_S) ** 2).sum(axis=1)
        push = np.zeros((t_global.shape[0], 3))  # at the shank; the thigh gets a third
        push[:, 2] = -world.impact_g * GRAVITY_M_S2 * IMPACT_SIGMA_S**2 * bump
        turn = world.impact_g * IMPACT_ROT_RAD_PER_G * bump[:, None]
        off1 = off1 + push / 3.0
        off2 = off2 + push
        R1 = R1 @ exp_so3(turn / 3.0 * world.impact_axes[0])
        R2 = R2 @ exp_so3(turn * world.impact_axes[1])
    p1 = seg.p_knee + np.einsum("mij,mj->mi", seg.R_thigh, off1)
    p2 = seg.p_knee + np.einsum("mij,mj->mi", seg.R_shank, off2)
    return R1, R2, p1, p2, seg, A2


def tissue_envelope(motion: Motion, tt: FloatArray, activity: FloatArray) -> FloatArray:
    """Amplitude (M,) in [0, 1] of the soft-tissue wobble at local times tt (M,) s.

    Soft-tissue artefact is driven by the segment's own motion and the muscles moving it (Leardini
    et al. 2005): full from ``TISSUE_FULL_RATE_RAD_S`` of thigh or shank rate, averaged over
    ``TISSUE_WINDOW_S`` (so it rises with the motion and fades after it), down to
    ``TISSUE_REST_SHARE`` in a held pose; times the exercise's ``activity``. A wobble at full amplitude
    through a held pose would be 25°/s of non-hinge rate with the leg still.
    """
    lo, hi = TISSUE_WINDOW_S
    offsets = np.linspace(lo, hi, _TISSUE_STEPS + 1)
    dt = (hi - lo) / _TISSUE_STEPS
    m = tt.shape[0]
    seg = motion.poses((tt[None, :] + offsets[:, None]).ravel())
    rate = np.zeros(m)
    for R in (seg.R_thigh, seg.R_shank):
        Rk = R.reshape(_TISSUE_STEPS + 1, m, 3, 3)
        turn = np.linalg.norm(log_so3(np.swapaxes(Rk[:-1], -1, -2) @ Rk[1:]), axis=-1) / dt
        rate = np.maximum(rate, turn.mean(axis=0))
    drive = smootherstep(rate / TISSUE_FULL_RATE_RAD_S)
    return activity * (TISSUE_REST_SHARE + (1.0 - TISSUE_REST_SHARE) * drive)


def measure(
    world: World,
    motion: Motion,
    t: FloatArray,
    t_start: float,
    disturbance: Disturbance | None,
) -> tuple[dict[str, FloatArray], Truth]:
    """Noise-free sensor signals and the truth at global times t (N,), of a motion starting at t_start."""
    n = t.shape[0]
    h = DIFF_STEP_S
    # t⁻: the previous row's time (the first row of a block takes the next row's step)
    step = np.diff(t, prepend=2.0 * t[0] - t[1]) if n > 1 else np.full(1, h)
    R1, R2, p1, p2, seg, A2 = sensor_poses(
        world, motion, np.concatenate((t - h, t, t + h, t - step)), t_start
    )
    signals: dict[str, FloatArray] = {}
    truth_q: list[FloatArray] = []
    moving = np.zeros(n, dtype=bool)
    mag_disturbed = np.zeros((n, 2), dtype=bool)
    for k, (R, p) in enumerate(((R1, p1), (R2, p2))):
        R0, Rprev = R[n : 2 * n], R[3 * n :]
        gyr = log_so3(np.swapaxes(Rprev, -1, -2) @ R0) / step[:, None]
        p_dd = (p[2 * n : 3 * n] - 2.0 * p[n : 2 * n] + p[:n]) / (h * h)
        R0T = np.swapaxes(R0, -1, -2)
        acc = np.einsum("mij,mj->mi", R0T, p_dd + np.array([0.0, 0.0, GRAVITY_M_S2]))
        field = world.m_earth if k == 0 else world.m_earth2
        m_earth = np.broadcast_to(field, (n, 3))
        mag_disturbed[:, k] = not np.array_equal(field, world.m_earth)
        if disturbance is not None and disturbance.sensor == k:
            wgt = disturbance.weight(t - t_start)
            m_earth = np.einsum("mij,j->mi", rot_z(wgt * disturbance.yaw), field)
            m_earth = m_earth + wgt[:, None] * disturbance.local
            mag_disturbed[:, k] |= wgt > 0.0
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


def sample_times(params: SimParams, k0: int, n: int, rng: np.random.Generator) -> FloatArray:
    k = np.arange(k0, k0 + n, dtype=np.float64)
    if params.irregular_dt:
        k = k + rng.uniform(-0.3, 0.3, n)
    return k / params.rate_hz


def mag_rows(params: SimParams, t: FloatArray, t_prev: float | None) -> BoolArray:
    """Rows carrying a new magnetometer sample (all rows when mag_rate_hz is None)."""
    if params.mag_rate_hz is None:
        return np.ones(t.shape[0], dtype=bool)
    tick = np.floor(t * params.mag_rate_hz + 1e-9)
    prev = np.concatenate(
        ([-np.inf if t_prev is None else np.floor(t_prev * params.mag_rate_hz + 1e-9)], tick[:-1])
    )
    return np.asarray(tick > prev, dtype=bool)


def add_noise(
    params: SimParams,
    world: World,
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
