"""Gyroscope readings stuck at the range limit (pipeline.gyro_saturation), alone and in the pipeline."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline import process
from pipeline.gyro_saturation import SaturationDetector, hinge_rates
from pipeline.recording import read_csv
from pipeline.simulate import SimParams, simulate
from tests.online_batch import check_online_equals_batch

DATA = Path(__file__).resolve().parents[1] / "data" / "dfjimu"


def int16_gyro(g: np.ndarray, limit_dps: float) -> np.ndarray:
    """g (N, 3) rad/s as a 16-bit gyroscope of range ±limit_dps reads it."""
    lsb = math.radians(limit_dps) / 32768.0
    counts: np.ndarray = np.clip(np.round(g / lsb), -32768, 32767)
    return counts * lsb


def swings(n: int, peak_dps: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) rad/s at 100 Hz: each axis a 1 Hz swing of a different peak, the first ``peak_dps``."""
    t = np.arange(n) * 0.01
    peaks = np.radians([peak_dps, 0.6 * peak_dps, 0.3 * peak_dps])
    g: np.ndarray = np.sin(2.0 * math.pi * t[:, None] + rng.uniform(0, 2 * math.pi, 3)) * peaks
    return g + rng.normal(0.0, 0.01, (n, 3))


def test_readings_at_the_limit_are_found_after_the_first_two_repeats_and_no_others() -> None:
    true = swings(500, 400.0, np.random.default_rng(0))
    read = int16_gyro(true, 250.0)
    # at the limit, or within the detector's tolerance of it (LIMIT_TOL = 1e-3: 33 counts)
    clipped = np.abs(true) >= math.radians(250.0) * (1 - 1e-3)
    det = SaturationDetector()
    found = det.observe(read)
    assert not (found & ~clipped).any()  # no false positives
    # each axis and sign misses only its first run's readings up to the second repeat at the limit
    runs = {(a, bool(read[k, a] > 0)) for k, a in zip(*np.nonzero(clipped), strict=True)}
    assert len(runs) == 2  # the 400°/s axis both ways; the others stay within the range
    assert clipped.sum() > 100
    assert (clipped & ~found).sum() <= 3 * len(runs)
    assert det.limit_rad_s == pytest.approx(math.radians(250.0), rel=1e-4)
    assert det.saturated_rows == int(found.any(axis=1).sum())


def test_rows_fed_one_at_a_time_find_the_same_readings() -> None:
    read = int16_gyro(swings(400, 380.0, np.random.default_rng(1)), 250.0)
    whole = SaturationDetector().observe(read)
    one = SaturationDetector()
    rows = np.concatenate([one.observe(read[k]) for k in range(len(read))])
    np.testing.assert_array_equal(rows, whole)


def test_unsaturated_readings_are_never_flagged() -> None:
    # fast swings within a wide range, quantised: readings repeat at slow moments and near the
    # peaks, none at a limit
    read = int16_gyro(swings(3000, 420.0, np.random.default_rng(2)), 2000.0)
    assert not SaturationDetector().observe(read).any()
    # the real hinge excerpt (swings of up to 400°/s, a 2000°/s range)
    rec = read_csv(DATA / "data_1D_02.first20s.csv")
    for g in (rec.gyr1, rec.gyr2):
        det = SaturationDetector()
        assert not det.observe(g).any()
        assert math.isnan(det.limit_rad_s)


def test_a_reading_beyond_a_limit_clears_it() -> None:
    det = SaturationDetector()
    g = np.zeros((7, 3))
    g[:, 0] = [3.0, 3.0, 3.0, 3.0, 3.2, 3.0, 3.0]  # a plateau, then a reading beyond it: no limit
    assert det.observe(g)[:, 0].tolist() == [False, False, True, True, False, False, False]
    g = np.zeros((3, 3))
    g[:, 0] = [3.2, 3.2, 3.2]  # the new peak repeats twice: the limit is there
    assert det.observe(g)[:, 0].tolist() == [False, False, True]
    assert det.limit_rad_s == 3.2


def test_a_peak_read_twice_is_no_limit() -> None:
    # the rate is flat at its peak: two samples either side of it can read the same count
    g = np.zeros((5, 3))
    g[:, 1] = [2.80, 2.9075, 2.9075, 2.85, 2.70]
    det = SaturationDetector()
    assert not det.observe(g).any()
    assert math.isnan(det.limit_rad_s)


def _hinge(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Both sensors' orientations, the axis in each frame and rates that obey the hinge."""
    r1 = Rotation.random(random_state=rng)
    j1 = rng.normal(size=3)
    j1 /= np.linalg.norm(j1)
    mount = Rotation.random(random_state=rng)  # sensor 2 in the thigh's frame at zero flexion
    j2 = mount.inv().apply(j1)
    theta = rng.uniform(0.2, 1.5)
    r2 = r1 * Rotation.from_rotvec(theta * j1) * mount
    w1 = rng.normal(0.0, 2.0, 3)
    rate = rng.uniform(3.0, 8.0)
    a = (r2.inv() * r1).as_matrix()
    w2 = a @ w1 + rate * j2
    wxyz = [3, 0, 1, 2]  # scipy's quaternions are xyzw
    return r1.as_quat()[wxyz], r2.as_quat()[wxyz], j2, w1, w2


@pytest.mark.parametrize("seed", range(5))
def test_the_hinge_rebuilds_saturated_components(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q1, q2, j2, w1, w2 = _hinge(rng)
    b = np.zeros(3)
    no = np.zeros(3, dtype=bool)
    # one saturated component of the shank's rate: read at half its magnitude
    i = int(np.argmax(np.abs(w2)))
    sat2 = no.copy()
    sat2[i] = True
    read2 = w2.copy()
    read2[i] *= 0.5
    out = hinge_rates(w1, read2, b, b, no, sat2, q1, q2, 0.0, j2, dt=0.0)
    assert out is not None
    np.testing.assert_allclose(out[1], w2, atol=1e-9)
    np.testing.assert_array_equal(out[0], w1)
    # two of the shank's: exact wherever the equations are well conditioned (the axis not too
    # close to the plane of the two saturated directions), and so for most choices
    rebuilt = 0
    for k in range(3):
        if k == i:
            continue
        two = sat2.copy()
        two[k] = True
        read = read2.copy()
        read[k] *= 0.5
        out = hinge_rates(w1, read, b, b, no, two, q1, q2, 0.0, j2, dt=0.0)
        if out is not None:
            np.testing.assert_allclose(out[1], w2, atol=1e-9)
            rebuilt += 1
    assert rebuilt >= 1
    # components of both sensors at once stay as read (both orientations lose rotation then)
    one1 = no.copy()
    one1[0] = True
    assert hinge_rates(w1, read2, b, b, one1, sat2, q1, q2, 0.0, j2, dt=0.0) is None
    # three are more than the equations can give
    three = np.ones(3, dtype=bool)
    assert hinge_rates(w1, read2, b, b, no, three, q1, q2, 0.0, j2, dt=0.0) is None


def test_a_rebuilt_rate_never_falls_below_the_reading() -> None:
    rng = np.random.default_rng(7)
    q1, q2, j2, w1, w2 = _hinge(rng)
    b = np.zeros(3)
    no = np.zeros(3, dtype=bool)
    sat2 = no.copy()
    sat2[0] = True
    read2 = w2.copy()
    read2[0] = 1.5 * w2[0]  # beyond what the hinge says: the true rate is at least the reading
    out = hinge_rates(w1, read2, b, b, no, sat2, q1, q2, 0.0, j2, dt=0.0)
    assert out is not None
    assert out[1][0] == read2[0]


@pytest.fixture(scope="module")
def clipped_walk():  # type: ignore[no-untyped-def]
    """30 s of simulated walking read by ±250°/s gyroscopes (the shank's swing reaches ~440°/s)."""
    sim = simulate(SimParams(exercise="walking", duration_s=30.0), np.random.default_rng(0))
    rec = sim.recording
    clipped = dataclasses.replace(rec, gyr1=int16_gyro(rec.gyr1, 250.0), gyr2=int16_gyro(rec.gyr2, 250.0))
    return sim, clipped


def test_walking_with_a_saturated_shank_gyroscope_keeps_the_angle(clipped_walk) -> None:  # type: ignore[no-untyped-def]
    sim, rec = clipped_walk
    assert (np.abs(rec.gyr2) >= math.radians(249.9)).any(axis=1).mean() > 0.01
    res = process(rec, seed=0)
    late = sim.truth.t >= 10.0
    rmse = float(np.sqrt(np.mean((res.angle_deg - sim.truth.angle_deg)[late] ** 2)))
    # the readings as they are lose a few degrees of the shank's rotation every stride: 2.6-38°
    # here before the rebuild (BENCHMARKS.md, session 21)
    assert rmse < 1.5
    note = res.summary.gyro_range
    assert note.startswith("gyroscope 2 at ±250 deg/s on ")
    assert "rebuilt from the hinge" in note
    assert any(line.startswith("gyro range") for line in res.summary.lines())


def test_online_equals_batch_on_a_saturated_recording(clipped_walk) -> None:  # type: ignore[no-untyped-def]
    _, rec = clipped_walk
    rec = rec.slice(0, 1500)
    pipe, frames, batch = check_online_equals_batch(rec, seed=3, chunk_size=97)
    assert pipe.summary().gyro_range == batch.summary.gyro_range
    # the live event log hears of it once: the shank's gyroscope's first reading at its limit
    flagged = [k for k, f in enumerate(frames) if "gyroscope_saturated" in f.events]
    first = np.flatnonzero(SaturationDetector().observe(rec.gyr2).any(axis=1))
    assert not SaturationDetector().observe(rec.gyr1).any()  # the thigh stays within the range
    assert first.size and flagged == [int(first[0])]


def test_an_unsaturated_recording_has_no_gyro_range_note() -> None:
    sim = simulate(SimParams(exercise="squats", duration_s=8.0), np.random.default_rng(1))
    assert process(sim.recording, seed=0).summary.gyro_range == ""
