"""Simulator physics checks against independent computations from the truth, plus API behaviour."""

from __future__ import annotations

import dataclasses
import io
from typing import Any

import numpy as np
import pytest

from pipeline import quaternion as quat
from pipeline.recording import Recording, read_csv, validate, write_csv
from pipeline.simulate import (
    TRUTH_COLUMNS,
    LiveSimulator,
    SimParams,
    SimParamsError,
    Simulation,
    read_truth_csv,
    simulate,
    write_truth_csv,
)

EXERCISES = ("walking", "squats", "knee_extension", "free")
UP = np.array([0.0, 0.0, 9.81])


def clean(**kwargs: Any) -> SimParams:
    """Noise-free, bias-free parameters."""
    base: dict[str, Any] = {
        "gyro_noise_rad_s": 0.0,
        "gyro_bias_rad_s": 0.0,
        "acc_noise": 0.0,
        "mag_noise": 0.0,
    }
    base.update(kwargs)
    return SimParams(**base)


def sim(seed: int = 0, **kwargs: Any) -> Simulation:
    return simulate(clean(**kwargs), np.random.default_rng(seed))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return quat.rotate(q, v)


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0)))


def integrate_gyro(q0: np.ndarray, gyr: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Strapdown integration with the simulator's convention: sample k is the mean body rate over the
    interval (t_k-1, t_k] it closes, so one rotation vector gyr_k·dt per step (what VQF and AQUA do)."""
    dt = np.diff(t)[:, None]
    rv = gyr[1:] * dt
    steps = quat.from_rotvec(rv)
    out = np.empty((t.shape[0], 4))
    out[0] = q0
    for k in range(steps.shape[0]):
        out[k + 1] = quat.normalize(quat.multiply(out[k], steps[k]))
    return out


def quat_angle_deg(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.rad2deg(2.0 * np.arccos(np.clip(np.abs(np.sum(p * q, axis=-1)), 0.0, 1.0)))


# ------------------------------------------------------------------ physics


@pytest.mark.parametrize("exercise", EXERCISES)
def test_at_rest_acc_is_gravity_up_in_sensor_frame(exercise: str) -> None:
    s = sim(1, exercise=exercise)
    rest = s.truth.t < 1.5  # stand_still_s = 2
    assert rest.sum() >= 100
    for acc, q, gyr in (
        (s.recording.acc1, s.truth.q1, s.recording.gyr1),
        (s.recording.acc2, s.truth.q2, s.recording.gyr2),
    ):
        expected = rotate(quat.conjugate(q[rest]), UP)
        np.testing.assert_allclose(acc[rest], expected, atol=1e-6)
        np.testing.assert_allclose(gyr[rest], 0.0, atol=1e-9)
    assert not s.truth.moving[rest].any()
    np.testing.assert_allclose(s.truth.angle_deg[rest], 0.0, atol=1e-12)


@pytest.mark.parametrize("exercise", EXERCISES)
def test_integrated_gyro_reproduces_orientation(exercise: str) -> None:
    s = sim(2, exercise=exercise, off_axis_deg=4.0)
    window = (s.truth.t >= 3.0) & (s.truth.t <= 13.0)  # 10 s of motion
    t = s.truth.t[window]
    for gyr, q in ((s.recording.gyr1, s.truth.q1), (s.recording.gyr2, s.truth.q2)):
        est = integrate_gyro(q[window][0], gyr[window], t)
        err = quat_angle_deg(est, q[window])
        assert err.max() < 0.01, f"{exercise}: drift {err.max():.4f} deg over 10 s"


def test_integrated_gyro_with_soft_tissue_at_high_rate() -> None:
    # 5-15 Hz wobble needs a rate well above 100 Hz for a sampled-rate integration to follow it
    s = sim(3, exercise="walking", duration_s=12.0, rate_hz=1000.0, soft_tissue=True)
    window = s.truth.t >= 2.0
    for gyr, q in ((s.recording.gyr1, s.truth.q1), (s.recording.gyr2, s.truth.q2)):
        est = integrate_gyro(q[window][0], gyr[window], s.truth.t[window])
        assert quat_angle_deg(est, q[window]).max() < 0.01


@pytest.mark.parametrize("exercise", EXERCISES)
def test_hinge_constraint_holds_for_ideal_hinge(exercise: str) -> None:
    s = sim(4, exercise=exercise)
    j1, j2 = s.truth.j1, s.truth.j2
    lhs = np.linalg.norm(np.cross(s.recording.gyr1, j1), axis=1)
    rhs = np.linalg.norm(np.cross(s.recording.gyr2, j2), axis=1)
    # exact for instantaneous rates; interval means (the gyroscope convention) of two frames that
    # also turn about other axes meet it to O(dt²): < 1e-3 rad/s at 100 Hz
    assert np.abs(lhs - rhs).max() < 1e-3
    # the earth-frame axes agree
    np.testing.assert_allclose(rotate(s.truth.q1, j1), rotate(s.truth.q2, j2), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(j1, axis=1), 1.0, atol=1e-12)


def test_hinge_constraint_is_broken_by_off_axis_motion() -> None:
    s = sim(4, exercise="squats", off_axis_deg=5.0)
    lhs = np.linalg.norm(np.cross(s.recording.gyr1, s.truth.j1), axis=1)
    rhs = np.linalg.norm(np.cross(s.recording.gyr2, s.truth.j2), axis=1)
    assert np.abs(lhs - rhs).max() > 0.01
    dev = angle_between_deg(rotate(s.truth.q1, s.truth.j1), rotate(s.truth.q2, s.truth.j2))
    # at ~90° flexion the shank axis leaves the thigh axis by about off_axis_deg (0.5-1 each, 2 components)
    assert 1.0 < dev.max() < 10.0


@pytest.mark.parametrize("exercise", EXERCISES)
def test_relative_rate_along_axis_integrates_to_angle(exercise: str) -> None:
    s = sim(5, exercise=exercise)
    rate = np.sum(s.recording.gyr2 * s.truth.j2, axis=1) - np.sum(s.recording.gyr1 * s.truth.j1, axis=1)
    t = s.truth.t
    # each sample is the mean rate over the interval it closes
    angle = np.concatenate(([0.0], np.cumsum(rate[1:] * np.diff(t))))
    err = np.rad2deg(angle) - (s.truth.angle_deg - s.truth.angle_deg[0])
    assert np.abs(err).max() < 0.1, f"{exercise}: {np.abs(err).max():.3f} deg"


@pytest.mark.parametrize(
    ("exercise", "lo", "hi", "peaks"),
    [
        ("walking", (45, 75), None, None),
        ("squats", (80, 100), 6, 6),
        ("knee_extension", (85, 95), 5, 5),
        ("free", (60, 120), None, None),
    ],
)
def test_angle_range_follows_protocol(
    exercise: str, lo: tuple[float, float], hi: int | None, peaks: int | None
) -> None:
    s = sim(6, exercise=exercise)
    a = s.truth.angle_deg
    assert a.min() >= -1e-9
    assert lo[0] <= a.max() <= lo[1]
    if exercise == "squats":
        # six separate excursions above 60°
        up = np.flatnonzero(np.diff((a > 60).astype(int)) == 1)
        assert up.size == peaks
        assert 20.0 < s.truth.t[-1] < 40.0
    if exercise == "knee_extension":
        # after sitting down: five extensions to below 10° from ~90°
        seated = s.truth.t > 5.5
        down = np.flatnonzero(np.diff((a[seated] < 10).astype(int)) == 1)
        assert down.size == peaks
        assert a[seated].max() > 80
    if exercise == "walking":
        stride = (s.truth.t > 5) & (s.truth.t < 50)
        # about one knee peak per second
        peaks_found = np.flatnonzero(np.diff((a[stride] > 45).astype(int)) == 1).size
        assert 35 <= peaks_found <= 55


def test_walking_turns_rotate_the_leg_about_vertical() -> None:
    s = sim(7, exercise="walking")
    heading = np.unwrap(quat.heading(s.truth.q1))
    assert np.ptp(heading) > np.deg2rad(90)
    # forward progression of the thigh sensor: tens of metres
    assert np.linalg.norm(s.truth.p1[-1, :2] - s.truth.p1[0, :2]) > 5.0


@pytest.mark.parametrize("exercise", ["walking", "squats", "free"])
def test_accelerometer_matches_second_derivative_of_position(exercise: str) -> None:
    # 5 kHz so that a plain 3-point second difference of the true positions is accurate to ~1 mm/s²
    # even with the 5-15 Hz wobble; the trajectories are C² (jerk may jump at profile knots)
    s = sim(8, exercise=exercise, duration_s=8.0, rate_hz=5000.0, soft_tissue=exercise == "walking")
    t = s.truth.t
    dt = 2e-4
    assert np.allclose(np.diff(t), dt)
    moving = s.truth.moving[1:-1]
    for acc, q, p in ((s.recording.acc1, s.truth.q1, s.truth.p1), (s.recording.acc2, s.truth.q2, s.truth.p2)):
        p_dd = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
        a_earth = rotate(q, acc) - UP
        err = np.linalg.norm(a_earth[1:-1] - p_dd, axis=1)
        assert err.max() < 0.005, f"{exercise}: {err.max():.4f} m/s²"
        assert np.linalg.norm(p_dd[moving], axis=1).mean() > 0.1  # the check is not vacuous


def test_lever_arm_terms_are_in_the_accelerometer() -> None:
    # a sensor further from the knee sees larger tangential/centripetal acceleration on the shank
    near = sim(9, exercise="knee_extension", sensor_distance_m=(0.1, 0.1))
    far = sim(9, exercise="knee_extension", sensor_distance_m=(0.1, 0.35))
    dyn_near = np.linalg.norm(rotate(near.truth.q2, near.recording.acc2) - UP, axis=1)
    dyn_far = np.linalg.norm(rotate(far.truth.q2, far.recording.acc2) - UP, axis=1)
    assert dyn_far.max() > 1.5 * dyn_near.max()
    np.testing.assert_array_equal(near.truth.angle_deg, far.truth.angle_deg)


def test_magnetometer_field_and_rate() -> None:
    s = sim(10, exercise="free", mag_rate_hz=25.0)
    m1 = s.recording.mag1
    assert m1 is not None and s.recording.mag2 is not None
    have = np.isfinite(m1[:, 0])
    assert 0.2 < have.mean() < 0.3  # 25 of 100 rows per second
    np.testing.assert_array_equal(have, np.isfinite(s.recording.mag2[:, 0]))
    m_earth = rotate(s.truth.q1[have], m1[have])
    np.testing.assert_allclose(
        m_earth,
        np.broadcast_to([0.0, 49 * np.cos(np.pi / 3), -49 * np.sin(np.pi / 3)], m_earth.shape),
        atol=1e-9,
    )
    validate(s.recording)
    assert s.recording.sample(int(np.flatnonzero(~have)[0])).mag1 is None
    assert not sim(10, magnetometer=False).recording.has_mag


def test_mag_disturbance_changes_heading_norm_and_dip_of_one_sensor() -> None:
    s = sim(11, exercise="walking", mag_disturbance=True)
    dist = s.truth.mag_disturbed
    assert dist.any() and not (dist[:, 0].any() and dist[:, 1].any())
    k = int(np.flatnonzero(dist.any(axis=0))[0])
    mag = (s.recording.mag1, s.recording.mag2)[k]
    q = (s.truth.q1, s.truth.q2)[k]
    assert mag is not None
    m_earth = rotate(q, mag)
    clean_rows = ~dist[:, k]
    np.testing.assert_allclose(np.linalg.norm(m_earth[clean_rows], axis=1), 49.0, atol=1e-9)
    strong = dist[:, k] & (np.abs(np.linalg.norm(m_earth, axis=1) - 49.0) > 1.0)
    assert strong.sum() > 300  # norm changes over a stretch of time (several seconds)
    yaw = np.rad2deg(np.arctan2(m_earth[:, 0], m_earth[:, 1]))
    assert np.abs(yaw[dist[:, k]]).max() > 20.0  # heading of the field rotates
    other = (s.recording.mag2, s.recording.mag1)[k]
    assert other is not None
    np.testing.assert_allclose(np.linalg.norm(other, axis=1), 49.0, atol=1e-9)


def test_mag_heading_offset_turns_sensor_2s_north_from_the_first_sample() -> None:
    s = sim(11, exercise="squats", mag_heading_offset_deg=150.0)
    assert s.recording.mag1 is not None and s.recording.mag2 is not None
    m1 = rotate(s.truth.q1, s.recording.mag1)
    m2 = rotate(s.truth.q2, s.recording.mag2)
    for m in (m1, m2):  # norm and dip as the Earth's
        np.testing.assert_allclose(np.linalg.norm(m, axis=1), 49.0, atol=1e-9)
        np.testing.assert_allclose(m[:, 2], -49.0 * np.sin(np.pi / 3), atol=1e-9)
    yaw1 = np.rad2deg(np.arctan2(m1[:, 0], m1[:, 1]))
    yaw2 = np.rad2deg(np.arctan2(m2[:, 0], m2[:, 1]))
    np.testing.assert_allclose((yaw1 - yaw2 + 180.0) % 360.0 - 180.0, 150.0, atol=1e-6)
    assert s.truth.mag_disturbed[:, 1].all() and not s.truth.mag_disturbed[:, 0].any()


def test_slip_changes_j2_and_nothing_else() -> None:
    base = sim(12, exercise="squats", soft_tissue=True)
    slip = sim(12, exercise="squats", soft_tissue=True, slip_at_s=12.0)
    bt, st = base.truth, slip.truth
    for name in ("t", "angle_deg", "j1", "q1", "p1", "p2"):
        np.testing.assert_array_equal(getattr(bt, name), getattr(st, name), err_msg=name)
    for name in ("t", "gyr1", "acc1", "mag1"):
        np.testing.assert_array_equal(
            getattr(base.recording, name), getattr(slip.recording, name), err_msg=name
        )
    before = bt.t < 12.0
    after = bt.t > 12.0 + 0.3
    np.testing.assert_array_equal(bt.j2[before], st.j2[before])
    np.testing.assert_array_equal(base.recording.gyr2[before], slip.recording.gyr2[before])
    assert angle_between_deg(bt.j2[after], st.j2[after]).min() > 1.0
    np.testing.assert_allclose(st.j2[after], np.broadcast_to(st.j2[-1], st.j2[after].shape), atol=1e-12)
    # the new j2 is the true axis again: ideal-hinge consistency after the slip (wobble aside)
    e1 = rotate(st.q1[after], st.j1[after])
    e2 = rotate(st.q2[after], st.j2[after])
    assert angle_between_deg(e1, e2).max() < 6.0


def test_heel_strikes_shock_the_accelerometers_and_nothing_else() -> None:
    """Walking with 4 g heel strikes: the shank accelerometer reads the shock (≈ 4 g more than the same
    walk without, about once per stride, the thigh about a third of it), the knee angle and sensor-1
    axis are untouched, and the draws of every other part of the simulation are unchanged."""
    base = sim(5, exercise="walking", duration_s=20.0)
    shock = sim(5, exercise="walking", duration_s=20.0, heel_strike_g=4.0)
    np.testing.assert_array_equal(base.truth.angle_deg, shock.truth.angle_deg)
    np.testing.assert_array_equal(base.truth.j1, shock.truth.j1)
    extra2 = np.linalg.norm(shock.recording.acc2 - base.recording.acc2, axis=1) / 9.81
    extra1 = np.linalg.norm(shock.recording.acc1 - base.recording.acc1, axis=1) / 9.81
    assert 3.0 < extra2.max() < 4.5
    assert 0.25 < extra1.max() / extra2.max() < 0.45
    # one shock per stride (0.9-1.05 Hz) over the ~15 s of full gait: sample-rows above 2 g, grouped
    hits = np.flatnonzero(extra2 > 2.0)
    strikes = 1 + int(np.sum(np.diff(shock.truth.t[hits]) > 0.3))
    assert 12 <= strikes <= 17
    # a jolt of the sensors, not of the knee: the orientation moves by a fraction of a degree
    assert quat_angle_deg(base.truth.q2, shock.truth.q2).max() < 1.0
    # no shock at rest
    rest = shock.truth.t < 2.0
    np.testing.assert_array_equal(base.recording.acc2[rest], shock.recording.acc2[rest])


def test_determinism_for_a_seed() -> None:
    params = SimParams(
        exercise="walking", duration_s=20.0, soft_tissue=True, mag_disturbance=True, irregular_dt=True
    )
    a = simulate(params, np.random.default_rng(42))
    b = simulate(params, np.random.default_rng(42))
    c = simulate(params, np.random.default_rng(43))
    for f in dataclasses.fields(Recording):
        np.testing.assert_array_equal(getattr(a.recording, f.name), getattr(b.recording, f.name))
    for name in ("angle_deg", "j1", "j2", "q1", "q2", "moving"):
        np.testing.assert_array_equal(getattr(a.truth, name), getattr(b.truth, name))
    assert not np.array_equal(a.recording.gyr1, c.recording.gyr1)


def test_noise_and_bias_statistics() -> None:
    params = SimParams(
        exercise="squats", gyro_noise_rad_s=0.01, gyro_bias_rad_s=0.02, acc_noise=0.1, mag_noise=0.5
    )
    noisy = simulate(params, np.random.default_rng(13))
    ideal = sim(13, exercise="squats")
    d = noisy.recording.gyr1 - ideal.recording.gyr1
    bias = d.mean(axis=0)
    assert 0.0 < np.abs(bias).max() < 0.1
    np.testing.assert_allclose((d - bias).std(axis=0), 0.01, rtol=0.1)
    np.testing.assert_allclose((noisy.recording.acc2 - ideal.recording.acc2).std(axis=0), 0.1, rtol=0.1)
    np.testing.assert_array_equal(noisy.truth.angle_deg, ideal.truth.angle_deg)


def test_soft_tissue_wobble_is_small_and_band_limited() -> None:
    base = sim(14, exercise="walking", duration_s=20.0)
    soft = sim(14, exercise="walking", duration_s=20.0, soft_tissue=True)
    np.testing.assert_array_equal(base.truth.angle_deg, soft.truth.angle_deg)
    dev = quat_angle_deg(base.truth.q1, soft.truth.q1)
    assert 0.5 < dev.max() < 3.5
    assert dev[soft.truth.t < 1.5].max() < 1e-9  # still at the start
    d = soft.recording.gyr2 - base.recording.gyr2
    spec = np.abs(np.fft.rfft(d[soft.truth.t > 4.0], axis=0)).sum(axis=1)
    freq = np.fft.rfftfreq(int((soft.truth.t > 4.0).sum()), 0.01)
    # slow movement-related artefact (0.5-3 Hz) plus skin vibration (5-15 Hz), nothing above
    assert spec[freq > 16.0].sum() < 0.1 * spec.sum()  # the rest is the gyro noise floor
    assert spec[(freq >= 4.5) & (freq <= 15.5)].sum() > 0.1 * spec.sum()
    # the non-hinge rate it adds stays physiological (tens of deg/s, not ~100)
    rms = np.degrees(np.sqrt(np.mean(np.sum(d[soft.truth.t > 4.0] ** 2, axis=1))))
    assert 3.0 < rms < 40.0


def test_soft_tissue_wobbles_with_the_motion_and_settles_in_a_held_pose() -> None:
    """Seated extensions: the wobble's non-hinge rate in the seated rests (the leg still for 0.6 s
    and more) is a small share of that while the knee moves; before, it wobbled at full amplitude
    through every rest (25°/s of non-hinge rate with the leg still)."""
    for seed in (0, 1, 2):
        kw: dict[str, Any] = dict(exercise="knee_extension", duration_s=20.0, magnetometer=False)
        base = sim(seed, **kw)
        soft = sim(seed, soft_tissue=True, **kw)
        extra = np.linalg.norm(soft.recording.gyr2 - base.recording.gyr2, axis=1)
        t = base.truth.t
        rate = np.abs(np.gradient(np.radians(base.truth.angle_deg), t))
        seated = t > 6.0  # sat down by 5.5 s
        moving = seated & (rate > 0.5)
        # still for the past 0.6 s (the wobble dies out over half a second after the motion)
        recent = np.convolve(rate > 1e-3, np.ones(60), mode="full")[: t.shape[0]]
        held = seated & (recent == 0)
        assert held.sum() > 100 and moving.sum() > 100
        rms_held = np.sqrt(np.mean(extra[held] ** 2))
        rms_moving = np.sqrt(np.mean(extra[moving] ** 2))
        assert rms_held < 0.2 * rms_moving, (seed, rms_held, rms_moving)


def test_irregular_timestamps() -> None:
    s = sim(15, exercise="squats", irregular_dt=True)
    dt = np.diff(s.recording.t)
    assert dt.min() > 0.0 and dt.std() > 1e-3
    validate(s.recording)
    assert abs(s.recording.rate_hz - 100.0) < 5.0


def test_aligned_mounting_axes() -> None:
    s = sim(16, mounting="aligned")
    np.testing.assert_allclose(s.truth.j1, np.broadcast_to([0.0, 1.0, 0.0], s.truth.j1.shape), atol=1e-15)
    np.testing.assert_allclose(s.truth.j2, np.broadcast_to([0.0, 1.0, 0.0], s.truth.j2.shape), atol=1e-15)
    # standing straight, aligned: the accelerometer reads +9.81 on z
    np.testing.assert_allclose(s.recording.acc1[0], UP, atol=1e-6)


def test_simulated_recordings_meet_the_csv_contract() -> None:
    params = SimParams(
        exercise="walking", duration_s=15.0, mag_rate_hz=50.0, soft_tissue=True, irregular_dt=True
    )
    s = simulate(params, np.random.default_rng(17))
    buf = io.StringIO()
    write_csv(s.recording, buf)
    back = read_csv(io.StringIO(buf.getvalue()))
    np.testing.assert_array_equal(back.gyr2, s.recording.gyr2)
    assert back.mag1 is not None and s.recording.mag1 is not None
    np.testing.assert_array_equal(back.mag1, s.recording.mag1)


def test_truth_csv_round_trip(tmp_path: Any) -> None:
    s = sim(18, exercise="squats", duration_s=8.0)
    path = tmp_path / "truth.csv"
    write_truth_csv(s.truth, path)
    assert path.read_text(encoding="utf-8").splitlines()[0] == ",".join(TRUTH_COLUMNS)
    table = read_truth_csv(path)
    expected = np.column_stack([s.truth.t, s.truth.angle_deg, s.truth.j1, s.truth.j2, s.truth.q1, s.truth.q2])
    np.testing.assert_array_equal(table, expected)


def test_short_recordings_are_allowed() -> None:
    # shorter than the stand-still: a still recording (the app tests use a few seconds)
    s = sim(22, exercise="squats", duration_s=1.0)
    assert len(s.recording) == 101 and not s.truth.moving.any()
    validate(s.recording)
    s = sim(22, exercise="walking", duration_s=4.0)
    assert len(s.recording) == 401
    validate(s.recording)


@pytest.mark.parametrize("exercise", ["walking", "squats", "knee_extension", "free"])
@pytest.mark.filterwarnings("error")
def test_motion_from_the_first_sample(exercise: str) -> None:
    """stand_still_s = 0: the knee moves from the first sample (two profile knots at t = 0 divided
    by zero before), and the protocol is the same as after a still start."""
    s = sim(3, exercise=exercise, duration_s=12.0, stand_still_s=0.0)
    validate(s.recording)
    assert np.isfinite(s.truth.angle_deg).all()
    assert s.truth.moving[: int(0.5 * 100)].any()
    assert s.truth.angle_deg.max() > 40.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("rate_hz", 0.0),
        ("mag_rate_hz", 500.0),
        ("duration_s", -3.0),
        ("exercise", "running"),
        ("acc_noise", -1.0),
        ("slip_at_s", -2.0),
        ("mag_heading_offset_deg", 200.0),
        ("heel_strike_g", -1.0),
    ],
)
def test_params_errors_name_the_field(field: str, value: object) -> None:
    with pytest.raises(SimParamsError, match=field):
        SimParams(**{field: value})


# ------------------------------------------------------------------ live


def test_live_simulator_streams_continuously_across_episodes() -> None:
    live = LiveSimulator(SimParams(exercise="squats", mag_rate_hz=50.0), rng=np.random.default_rng(19))
    blocks = [live.next_simulation(500) for _ in range(16)]  # 80 s: several squat episodes
    t = np.concatenate([b.truth.t for b in blocks])
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)
    q2 = np.concatenate([b.truth.q2 for b in blocks])
    step = quat_angle_deg(q2[1:], q2[:-1])
    assert step.max() < 3.0  # no jumps at episode joins (≤ 300 deg/s)
    angle = np.concatenate([b.truth.angle_deg for b in blocks])
    assert np.flatnonzero(np.diff((angle > 60).astype(int)) == 1).size >= 12
    mag = np.concatenate([b.recording.mag1 for b in blocks if b.recording.mag1 is not None])
    np.testing.assert_array_equal(np.isfinite(mag[:, 0]), np.arange(t.shape[0]) % 2 == 0)
    for b in blocks:
        validate(b.recording)


def test_live_walking_continues_where_it_stopped() -> None:
    live = LiveSimulator(SimParams(exercise="walking", duration_s=20.0), rng=np.random.default_rng(20))
    blocks = [live.next_simulation(1000) for _ in range(5)]
    p1 = np.concatenate([b.truth.p1 for b in blocks])
    assert np.linalg.norm(np.diff(p1, axis=0), axis=1).max() < 0.05  # ≤ 5 m/s
    assert np.linalg.norm(p1[-1, :2] - p1[0, :2]) > 2.0


def test_live_samples_and_determinism() -> None:
    a = LiveSimulator(SimParams(exercise="knee_extension", mag_rate_hz=20.0), rng=np.random.default_rng(21))
    b = LiveSimulator(SimParams(exercise="knee_extension", mag_rate_hz=20.0), rng=np.random.default_rng(21))
    sa, sb = a.next_block(250), b.next_block(250)
    assert len(sa) == 250
    assert all(x.t == y.t and np.array_equal(x.gyr2, y.gyr2) for x, y in zip(sa, sb, strict=True))
    assert [s.mag1 is not None for s in sa[:10]] == [True, False, False, False, False] * 2
    it = iter(a)
    more = [next(it) for _ in range(150)]
    assert more[0].t == pytest.approx(2.5)
    assert all(m.gyr1.shape == (3,) and m.acc2.shape == (3,) for m in more)
    with pytest.raises(ValueError, match="n must be"):
        a.next_block(0)
