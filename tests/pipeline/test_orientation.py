"""Orientation filters on synthetic motion: convergence, 6D heading, mag disturbances, online == batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pipeline import quaternion as quat
from pipeline.orientation import (
    DEFAULT_FILTER,
    FILTER_NAMES,
    AquaFilter,
    AquaParams,
    AquaParamsError,
    OrientationFilter,
    OrientationInputError,
    UnknownFilterError,
    VqfFilter,
    VqfParams,
    make_orientation_filter,
)
from pipeline.orientation.metrics import orientation_errors

G = 9.81
#: earth-frame (ENU) magnetic field, µT: north and dipping down, about 44 µT
MAG_EARTH = np.array([0.0, 20.0, -40.0])
UP = np.array([0.0, 0.0, 1.0])


@dataclass
class Motion:
    dt: np.ndarray  # (N,) s
    q: np.ndarray  # (N, 4) true q_earth_sensor
    gyr: np.ndarray  # (N, 3) rad/s
    acc: np.ndarray  # (N, 3) m/s²
    mag: np.ndarray  # (N, 3) µT


def synth_motion(
    rng: np.random.Generator, *, duration: float, rate: float, amp: float = 1.0, noise: float = 0.0
) -> Motion:
    """Pure rotation about the sensor origin: ω is a sum of random sinusoids, integrated exactly."""
    n = round(duration * rate)
    t = np.arange(n) / rate
    freqs = rng.uniform(0.05, 0.5, size=(3, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(3, 3))
    omega = amp * np.sum(np.sin(2 * np.pi * freqs[None] * t[:, None, None] + phases[None]), axis=2) / 3.0
    dt = np.full(n, 1.0 / rate)
    steps = quat.from_rotvec(omega * dt[:, None])
    q = np.empty((n, 4))
    q[0] = quat.normalize(rng.normal(size=4))
    for k in range(1, n):
        q[k] = quat.multiply(q[k - 1], steps[k])
    q = quat.normalize(q)
    qc = quat.conjugate(q)
    acc = quat.rotate(qc, G * UP)
    mag = quat.rotate(qc, MAG_EARTH)
    if noise > 0.0:
        omega = omega + rng.normal(scale=noise, size=omega.shape)
        acc = acc + rng.normal(scale=10 * noise, size=acc.shape)
        mag = mag + rng.normal(scale=20 * noise, size=mag.shape)
    return Motion(dt=dt, q=q, gyr=omega, acc=acc, mag=mag)


def tilt_of(q: np.ndarray) -> np.ndarray:
    """Earth 'up' in sensor coordinates, (..., 3): everything about q except the heading."""
    return quat.rotate(quat.conjugate(q), UP)


def filters(rate: float) -> list[OrientationFilter]:
    return [make_orientation_filter(name, rate_hz=rate) for name in FILTER_NAMES]


# --- factory ---------------------------------------------------------------------------------------------


def test_factory_names_and_types() -> None:
    assert FILTER_NAMES == ("aqua", "vqf")
    assert DEFAULT_FILTER in FILTER_NAMES
    assert isinstance(make_orientation_filter("aqua", rate_hz=100.0), AquaFilter)
    assert isinstance(make_orientation_filter("vqf", rate_hz=100.0), VqfFilter)
    for f in filters(100.0):
        assert isinstance(f, OrientationFilter)
        assert not f.initialized
        np.testing.assert_array_equal(f.quat, [1.0, 0.0, 0.0, 0.0])


def test_factory_rejects_bad_name_and_params() -> None:
    with pytest.raises(ValueError, match="'madgwick'"):
        make_orientation_filter("madgwick", rate_hz=100.0)
    with pytest.raises(UnknownFilterError, match="AquaParams"):
        make_orientation_filter("aqua", rate_hz=100.0, params=VqfParams())
    with pytest.raises(UnknownFilterError, match="VqfParams"):
        make_orientation_filter("vqf", rate_hz=100.0, params=AquaParams())


def test_params_validation_names_field() -> None:
    with pytest.raises(AquaParamsError, match="alpha"):
        AquaParams(alpha=1.5)
    with pytest.raises(AquaParamsError, match="rest_tau"):
        AquaParams(rest_tau=-1.0)
    with pytest.raises(AquaParamsError, match="no field"):
        AquaParams().replace(alfa=0.1)
    with pytest.raises(ValueError, match="tau_acc"):
        VqfParams(tau_acc=float("nan"))


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_input_validation(name: str) -> None:
    f = make_orientation_filter(name, rate_hz=100.0)
    with pytest.raises(OrientationInputError, match="gyr"):
        f.update([0.0, 0.0], [0.0, 0.0, G], None, 0.01)
    with pytest.raises(OrientationInputError, match="dt"):
        f.update([0.0, 0.0, 0.0], [0.0, 0.0, G], None, 0.0)
    with pytest.raises(OrientationInputError, match="acc"):
        f.update([0.0, 0.0, 0.0], [0.0, np.nan, G], None, 0.01)
    with pytest.raises(OrientationInputError, match="mag"):
        f.update(np.zeros(3), np.array([0.0, 0.0, G]), np.array([1.0, np.nan, 2.0]), 0.01)
    with pytest.raises(OrientationInputError, match="gyr"):
        f.update(np.array([0.0, np.inf, 0.0]), np.array([0.0, 0.0, G]), None, 0.01)
    with pytest.raises(OrientationInputError, match="dt"):
        f.update(np.zeros(3), np.array([0.0, 0.0, G]), None, float("nan"))
    # rejected samples leave the filter untouched
    assert not f.initialized
    gyr = np.zeros((3, 3))
    acc = np.tile([0.0, 0.0, G], (3, 1))
    mag = np.tile(MAG_EARTH, (3, 1))
    mag[1, 0] = np.nan
    with pytest.raises(OrientationInputError, match="mag row 1"):
        f.update_batch(gyr, acc, mag, 0.01)
    with pytest.raises(OrientationInputError, match="dt row 2"):
        f.update_batch(gyr, acc, None, [0.01, 0.01, -0.01])
    with pytest.raises(OrientationInputError, match="acc must have shape"):
        f.update_batch(gyr, acc[:2], None, 0.01)


# --- initialisation and convergence -----------------------------------------------------------------------


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_initialises_from_first_sample(name: str) -> None:
    rng = np.random.default_rng(1)
    m = synth_motion(rng, duration=0.05, rate=100.0)
    f = make_orientation_filter(name, rate_hz=100.0)
    f.update(m.gyr[0], m.acc[0], m.mag[0], m.dt[0])
    assert f.initialized
    # acc + mag fix the whole orientation at once
    assert float(quat.angle_between(f.quat, m.q[0], degrees=True)) < 1.0


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_converges_to_true_orientation_9d(name: str) -> None:
    rng = np.random.default_rng(2)
    rate = 100.0
    m = synth_motion(rng, duration=150.0, rate=rate, noise=0.002)
    # the first sample pretends a pose 40° off in heading and 30° off in tilt
    wrong = quat.multiply(
        quat.multiply(quat.rotz(np.radians(40.0)), quat.from_rotvec([np.radians(30.0), 0, 0])), m.q[0]
    )
    acc0 = quat.rotate(quat.conjugate(wrong), G * UP)
    mag0 = quat.rotate(quat.conjugate(wrong), MAG_EARTH)
    f = make_orientation_filter(name, rate_hz=rate)
    f.update(m.gyr[0], acc0, mag0, m.dt[0])
    assert float(quat.angle_between(f.quat, m.q[0], degrees=True)) > 30.0
    q = f.update_batch(m.gyr[1:], m.acc[1:], m.mag[1:], m.dt[1:])
    err = quat.angle_between(q, m.q[1:], degrees=True)
    last10 = slice(-int(10 * rate), None)
    assert float(np.max(err[last10])) < 1.0, float(np.max(err[last10]))


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_converges_in_inclination_6d(name: str) -> None:
    rng = np.random.default_rng(3)
    rate = 100.0
    m = synth_motion(rng, duration=40.0, rate=rate, noise=0.002)
    wrong = quat.multiply(quat.from_rotvec([0, np.radians(35.0), 0]), m.q[0])
    f = make_orientation_filter(name, rate_hz=rate)
    q0 = f.update(m.gyr[0], quat.rotate(quat.conjugate(wrong), G * UP), None, m.dt[0])
    assert np.degrees(np.arccos(np.dot(tilt_of(q0), tilt_of(m.q[0])))) > 30.0
    q = f.update_batch(m.gyr[1:], m.acc[1:], None, m.dt[1:])
    incl = np.degrees(np.arccos(np.clip(np.sum(tilt_of(q) * tilt_of(m.q[1:]), axis=1), -1, 1)))
    assert float(np.max(incl[-1000:])) < 0.5, float(np.max(incl[-1000:]))


@pytest.mark.parametrize("name", FILTER_NAMES)
@pytest.mark.parametrize("online", [True, False])
def test_irregular_steps_integrate_the_actual_dt(name: str, online: bool) -> None:
    """A turn about the vertical at 1 rad/s, with a fifth of the samples dropped and ±20 % timestamp
    jitter: the heading turned is the rate times the elapsed time, not times the sample count."""
    rng = np.random.default_rng(7)
    rate, omega = 100.0, 1.0
    dt = np.where(rng.random(400) < 0.2, 2.0, 1.0) / rate * rng.uniform(0.8, 1.2, 400)
    gyr = np.tile([0.0, 0.0, omega], (400, 1))
    acc = np.tile(G * UP, (400, 1))
    f = make_orientation_filter(name, rate_hz=rate)
    if online:
        q = np.array([f.update(gyr[k], acc[k], None, float(dt[k])) for k in range(400)])
    else:
        q = f.update_batch(gyr, acc, None, dt)
    turned = np.degrees(np.unwrap(quat.heading(q)) - quat.heading(q[0]))
    expected = np.degrees(omega * (np.cumsum(dt) - dt[0]))
    assert float(np.max(np.abs(turned - expected))) < 0.5, float(np.max(np.abs(turned - expected)))


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_6d_heading_stays_put(name: str) -> None:
    rng = np.random.default_rng(4)
    rate = 100.0
    m = synth_motion(rng, duration=60.0, rate=rate, amp=1.5)
    f = make_orientation_filter(name, rate_hz=rate)
    q = f.update_batch(m.gyr, m.acc, None, m.dt)
    err = quat.multiply(q, quat.conjugate(m.q))
    psi = np.degrees(np.unwrap(quat.heading(quat.canonical(err))))
    # the heading offset is arbitrary but constant: no drift, no jumps
    assert float(np.max(np.abs(psi - psi[0]))) < 1.0, float(np.max(np.abs(psi - psi[0])))
    assert float(np.max(np.abs(np.diff(psi)))) < 0.05


def test_aqua_rate_independent_gains() -> None:
    """The same motion at 50 Hz and 400 Hz converges alike (gains are per second, not per sample)."""
    errs = []
    for rate in (50.0, 400.0):
        rng = np.random.default_rng(5)
        m = synth_motion(rng, duration=20.0, rate=rate)
        wrong = quat.multiply(quat.rotz(np.radians(30.0)), m.q[0])
        f = AquaFilter(rate_hz=rate)
        f.update(m.gyr[0], m.acc[0], quat.rotate(quat.conjugate(wrong), MAG_EARTH), m.dt[0])
        q = f.update_batch(m.gyr[1:], m.acc[1:], m.mag[1:], m.dt[1:])
        errs.append(float(quat.angle_between(q[-1], m.q[-1], degrees=True)))
    assert 5.0 < errs[0] < 30.0
    assert abs(errs[0] - errs[1]) < 0.1 * errs[0], errs


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_lower_mag_rate_converges_like_full_rate(name: str) -> None:
    rate = 100.0
    errs = []
    for every in (1, 4):
        rng = np.random.default_rng(6)
        m = synth_motion(rng, duration=30.0, rate=rate)
        wrong = quat.multiply(quat.rotz(np.radians(30.0)), m.q[0])
        mag = m.mag.copy()
        mask = np.arange(len(mag)) % every != 0
        mag[mask] = np.nan
        params = VqfParams(mag_rate_hz=rate / every) if name == "vqf" else None
        f = make_orientation_filter(name, rate_hz=rate, params=params)
        f.update(m.gyr[0], m.acc[0], quat.rotate(quat.conjugate(wrong), MAG_EARTH), m.dt[0])
        q = f.update_batch(m.gyr[1:], m.acc[1:], mag[1:], m.dt[1:])
        errs.append(float(quat.angle_between(q[-1], m.q[-1], degrees=True)))
    assert errs[0] < 25.0
    assert abs(errs[0] - errs[1]) < 0.15 * errs[0] + 0.2, errs


# --- magnetic disturbances (AQUA) ---------------------------------------------------------------------


def _two_aqua_after(m: Motion, k: int, params: AquaParams) -> tuple[AquaFilter, AquaFilter]:
    a = AquaFilter(params, rate_hz=100.0)
    b = AquaFilter(params, rate_hz=100.0)
    for f in (a, b):
        f.update_batch(m.gyr[:k], m.acc[:k], m.mag[:k], m.dt[:k])
    return a, b


@pytest.mark.parametrize("rejection", [True, False])
def test_aqua_one_step_mag_disturbance_never_moves_roll_pitch(rejection: bool) -> None:
    rng = np.random.default_rng(7)
    m = synth_motion(rng, duration=20.0, rate=100.0)
    k = 1500
    a, b = _two_aqua_after(m, k, AquaParams(mag_rejection=rejection))
    disturbed = 3.0 * quat.rotate(quat.from_rotvec([0.5, -1.0, 2.0]), m.mag[k])
    qa = a.update(m.gyr[k], m.acc[k], disturbed, m.dt[k])
    qb = b.update(m.gyr[k], m.acc[k], None, m.dt[k])
    np.testing.assert_allclose(tilt_of(qa), tilt_of(qb), atol=1e-12)
    if rejection:
        assert a.mag_disturbed and a.mag_disturbed_count == 1
        np.testing.assert_array_equal(qa, qb)
    else:
        assert not a.mag_disturbed
        assert float(quat.angle_between(qa, qb)) > 0.0


def test_aqua_rejects_sustained_disturbance() -> None:
    """A 5 s field deflection (a magnet nearby) is detected and barely moves the heading."""
    rng = np.random.default_rng(8)
    rate = 100.0
    m = synth_motion(rng, duration=30.0, rate=rate, noise=0.001)
    mag = m.mag.copy()
    dist = slice(int(15 * rate), int(20 * rate))
    # add a 25 µT field along earth east: norm and dip change, heading would turn by tens of degrees
    mag[dist] += quat.rotate(quat.conjugate(m.q[dist]), [25.0, 0.0, 0.0])
    result = {}
    for rejection in (True, False):
        f = AquaFilter(AquaParams(mag_rejection=rejection, beta=0.005), rate_hz=rate)
        q, flags = f.update_batch_with_flags(m.gyr, m.acc, mag, m.dt)
        result[rejection] = float(np.max(quat.angle_between(q[dist], m.q[dist], degrees=True)))
        if rejection:
            assert np.mean(flags[dist]) > 0.95
            assert not np.any(flags[: int(14 * rate)])
    # the low-passed norm/dip (mag_current_tau) needs ~5 samples to cross the thresholds, so ~1° leaks in
    assert result[True] < 2.0, result
    assert result[False] > 10.0 * result[True], result


# --- online == batch -----------------------------------------------------------------------------------


def _mag_with_gaps(m: Motion, rng: np.random.Generator) -> np.ndarray:
    mag = m.mag.copy()
    mag[np.arange(len(mag)) % 4 != 0] = np.nan  # magnetometer at a quarter of the rate
    mag[rng.choice(len(mag), size=20, replace=False)] = np.nan  # and some dropped samples
    return mag


@pytest.mark.parametrize("name", FILTER_NAMES)
@pytest.mark.parametrize("with_mag", [True, False])
def test_online_equals_batch(name: str, with_mag: bool) -> None:
    rng = np.random.default_rng(9)
    m = synth_motion(rng, duration=8.0, rate=100.0, noise=0.003)
    m.acc[300:320] *= 1.4  # a burst of linear acceleration
    m.gyr[700:] += 0.005  # a bias appears: the rest/bias estimators must stay in sync too
    mag = _mag_with_gaps(m, rng) if with_mag else None
    dt = m.dt * rng.uniform(0.8, 1.2, size=m.dt.shape)  # irregular steps
    online = make_orientation_filter(name, rate_hz=100.0)
    q_online = np.empty((len(dt), 4))
    b_online = np.empty((len(dt), 3))
    for k in range(len(dt)):
        q_online[k] = online.update(
            m.gyr[k], m.acc[k], None if mag is None or np.isnan(mag[k, 0]) else mag[k], dt[k]
        )
        b_online[k] = online.bias
    batch = make_orientation_filter(name, rate_hz=100.0)
    q_batch = batch.update_batch(m.gyr, m.acc, mag, dt)
    np.testing.assert_array_equal(q_online, q_batch)
    np.testing.assert_array_equal(b_online, batch.batch_bias)  # what the pipeline subtracts, row by row
    assert online.mag_disturbed == batch.mag_disturbed
    # chunked batches continue the same state
    chunked = make_orientation_filter(name, rate_hz=100.0)
    parts = [
        chunked.update_batch(m.gyr[s], m.acc[s], None if mag is None else mag[s], dt[s])
        for s in (slice(0, 1), slice(1, 333), slice(333, None))
    ]
    np.testing.assert_array_equal(np.concatenate(parts), q_batch)


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_bias_estimate_of_a_still_sensor(name: str) -> None:
    """A still sensor reads its gyroscope bias; both filters estimate it (the pipeline subtracts it)."""
    bias = np.array([0.012, -0.008, 0.015])  # rad/s, 0.5-0.9 °/s: a typical MEMS gyro
    n = 600
    rng = np.random.default_rng(4)
    gyr = bias + rng.normal(0.0, 0.002, (n, 3))
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.02, (n, 3))
    f = make_orientation_filter(name, rate_hz=100.0)
    f.update_batch(gyr, acc, None, 0.01)
    assert f.batch_bias.shape == (n, 3)
    np.testing.assert_allclose(f.batch_bias[0], 0.0, atol=1e-3)  # nothing known at the start
    np.testing.assert_allclose(f.batch_bias[-1], bias, atol=0.002)
    np.testing.assert_allclose(f.bias, f.batch_bias[-1])


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_all_nan_mag_online_means_no_sample(name: str) -> None:
    rng = np.random.default_rng(12)
    m = synth_motion(rng, duration=1.0, rate=100.0)
    a = make_orientation_filter(name, rate_hz=100.0)
    b = make_orientation_filter(name, rate_hz=100.0)
    for k in range(len(m.dt)):
        mag = m.mag[k] if k % 3 == 0 else None
        qa = a.update(m.gyr[k], m.acc[k], mag, m.dt[k])
        qb = b.update(
            m.gyr[k].tolist(), m.acc[k].tolist(), np.full(3, np.nan) if mag is None else mag, m.dt[k]
        )
        np.testing.assert_array_equal(qa, qb)


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_reset_restarts(name: str) -> None:
    rng = np.random.default_rng(10)
    m = synth_motion(rng, duration=3.0, rate=100.0)
    f = make_orientation_filter(name, rate_hz=100.0)
    first = f.update_batch(m.gyr, m.acc, m.mag, m.dt)
    f.reset()
    assert not f.initialized
    np.testing.assert_array_equal(f.update_batch(m.gyr, m.acc, m.mag, m.dt), first)


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_a_new_rate_keeps_the_orientation_and_the_bias(name: str) -> None:
    """A 50 Hz stream fed to a filter made for 100 Hz: told the rate after 2 s, the filter goes on
    from where it stands (no restart) and tracks the motion as one made for 50 Hz does."""
    rng = np.random.default_rng(13)
    m = synth_motion(rng, duration=6.0, rate=50.0, noise=0.002)
    f = make_orientation_filter(name, rate_hz=100.0)
    ref = make_orientation_filter(name, rate_hz=50.0)
    f.update_batch(m.gyr[:100], m.acc[:100], None, m.dt[:100])
    q_before, bias_before = f.quat, f.bias
    f.set_rate(50.0)
    np.testing.assert_array_equal(f.quat, q_before)
    np.testing.assert_array_equal(f.bias, bias_before)
    q = f.update_batch(m.gyr[100:], m.acc[100:], None, m.dt[100:])
    q_ref = ref.update_batch(m.gyr, m.acc, None, m.dt)[100:]
    tilt_err = np.degrees(np.arccos(np.clip(np.sum(tilt_of(q) * tilt_of(m.q[100:]), axis=1), -1.0, 1.0)))
    ref_err = np.degrees(np.arccos(np.clip(np.sum(tilt_of(q_ref) * tilt_of(m.q[100:]), axis=1), -1.0, 1.0)))
    assert tilt_err.max() < 2.0 and tilt_err.mean() < ref_err.mean() + 0.5, (tilt_err.max(), ref_err.mean())
    with pytest.raises(ValueError):
        f.set_rate(0.0)


def test_metrics_remove_constant_heading_offset() -> None:
    rng = np.random.default_rng(11)
    q_ref = quat.normalize(rng.normal(size=(200, 4)))
    tilt_err = quat.from_rotvec(np.tile([np.radians(2.0), 0.0, 0.0], (200, 1)))
    q_est = quat.multiply(quat.rotz(np.radians(50.0)), quat.multiply(tilt_err, q_ref))
    e = orientation_errors(q_est, q_ref, np.ones(200, dtype=bool))
    assert np.isclose(e.heading_offset_deg, 50.0, atol=1e-6)
    assert np.isclose(e.total_deg, 2.0, atol=1e-6)
    assert np.isclose(e.inclination_deg, 2.0, atol=1e-6)
    raw = orientation_errors(q_est, q_ref, np.ones(200, dtype=bool), remove_heading_offset=False)
    assert raw.total_deg > 49.0
