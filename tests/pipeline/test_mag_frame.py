"""The magnetometer-frame check (pipeline.mag_frame) on real BROAD readings and in the pipeline."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pipeline import PipelineParams, process
from pipeline.mag_frame import ALIGNED, INCONSISTENT, M_STATUS, UNDECIDED, MagFrameCheck
from pipeline.recording import Recording
from pipeline.sim.params import Exercise
from pipeline.simulate import SimParams, simulate
from tests.online_batch import check_online_equals_batch

REPO = Path(__file__).resolve().parents[2]
EXCERPT = REPO / "tests" / "data" / "broad" / "07_undisturbed_fast_rotation_B_16s-46s_every2nd.csv.gz"
#: an MPU-9250's AK8963 readings in the gyroscope's axes: (y, x, −z)
AK8963 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture(scope="module")
def broad() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = np.loadtxt(EXCERPT, delimiter=",", skiprows=1)
    dt = np.full(len(d), float(np.median(np.diff(d[:, 0]))))
    return d[:, 1:4], d[:, 7:10], dt


def test_a_real_magnetometer_in_its_gyroscopes_frame_is_aligned(broad: tuple[np.ndarray, ...]) -> None:
    gyr, mag, dt = broad
    check = MagFrameCheck()
    m1, m2 = check.apply((gyr, gyr), (mag, mag), dt)
    assert list(check.sc[:, M_STATUS]) == [ALIGNED, ALIGNED]
    np.testing.assert_array_equal(m1, mag)  # passed on unchanged
    np.testing.assert_array_equal(m2, mag)
    assert check.status() == "sensor 1 aligned, sensor 2 aligned"


@pytest.mark.parametrize(
    ("board", "axes", "named"),
    [
        ("MPU-9250 (AK8963)", AK8963, "(+y, +x, -z)"),
        ("LSM9DS1 (x reversed)", np.diag([-1.0, 1.0, 1.0]), "(+x, -y, -z)"),
    ],
)
def test_real_readings_in_other_axes_are_dropped_and_the_axes_named(
    broad: tuple[np.ndarray, ...], board: str, axes: np.ndarray, named: str
) -> None:
    gyr, mag, dt = broad
    check = MagFrameCheck()
    m1, m2 = check.apply((gyr, gyr), (mag, mag @ axes.T), dt)
    assert check.sc[1, M_STATUS] == INCONSISTENT, board
    assert check.sc[0, M_STATUS] in (UNDECIDED, ALIGNED)
    dropped = np.flatnonzero(np.isnan(m2[:, 0]))
    assert dropped.size > 0  # at row 2495 of 4286: the excerpt's first slow-ended turns come late
    assert np.all(np.isnan(m1[dropped[0] :])) and np.all(np.isnan(m2[dropped[0] :]))  # both, from then on
    np.testing.assert_array_equal(m1[: dropped[0]], mag[: dropped[0]])
    assert "sensor 2 inconsistent" in check.status()
    assert named in check.status()  # −C sees the same turns as C: a reflection is named as −C
    assert check.status().endswith("magnetometers ignored")


def test_the_check_decides_the_same_row_by_row_and_in_blocks(broad: tuple[np.ndarray, ...]) -> None:
    gyr, mag, dt = broad
    swapped = mag @ AK8963.T
    whole = MagFrameCheck().apply((gyr, gyr), (mag, swapped), dt)
    rows = MagFrameCheck()
    parts = [
        rows.apply((gyr[k : k + 1], gyr[k : k + 1]), (mag[k : k + 1], swapped[k : k + 1]), dt[k : k + 1])
        for k in range(800)
    ]
    for n in range(2):
        np.testing.assert_array_equal(np.concatenate([p[n] for p in parts]), whole[n][:800])


def _sim(exercise: Exercise, seed: int) -> tuple[Recording, np.ndarray, np.ndarray]:
    sim = simulate(
        SimParams(exercise=exercise, soft_tissue=True, off_axis_deg=3.0), np.random.default_rng(seed)
    )
    return sim.recording, sim.truth.t, sim.truth.angle_deg


def _late_rmse(angle: np.ndarray, t: np.ndarray, truth: np.ndarray) -> float:
    e = angle - truth
    return float(np.sqrt(np.mean(e[t >= 10.0] ** 2)))


def test_a_simulated_magnetometer_in_its_frame_changes_nothing() -> None:
    rec, _, _ = _sim("walking", 1)
    on = process(rec, seed=1)
    off = process(rec, PipelineParams(check_magnetometer_frame=False), seed=1)
    np.testing.assert_array_equal(on.angle_deg, off.angle_deg)
    assert on.summary.magnetometer == "sensor 1 aligned, sensor 2 aligned"
    assert off.summary.magnetometer == ""


def test_swapped_magnetometers_are_dropped_and_the_knee_reads_as_without_them() -> None:
    """Seated knee extensions, both sensors' readings in AK8963 axes: dropped 1.4° after 10 s (seed
    0), as without magnetometer (1.4°). With the check off they read 106.7° until session 22; since
    then the impossible angle they give refutes them too (1.5°)."""
    rec, t, truth = _sim("knee_extension", 0)
    swapped = dataclasses.replace(rec, mag1=rec.mag1 @ AK8963.T, mag2=rec.mag2 @ AK8963.T)
    six_d = dataclasses.replace(rec, mag1=None, mag2=None)
    on = process(swapped, seed=0)
    off = process(swapped, PipelineParams(check_magnetometer_frame=False), seed=0)
    ref = process(six_d, seed=0)
    assert "inconsistent" in on.summary.magnetometer
    assert on.summary.magnetometer.endswith("magnetometers ignored")
    assert _late_rmse(on.angle_deg, t, truth) < _late_rmse(ref.angle_deg, t, truth) + 0.5
    assert _late_rmse(off.angle_deg, t, truth) < _late_rmse(ref.angle_deg, t, truth) + 0.5


def test_until_they_are_dropped_magnetometers_do_not_take_back_an_impossible_branch() -> None:
    """Seated knee extensions, sensor 2's readings in AK8963 axes (dropped at 14.6 s on seed 1):
    before that, each time an impossible angle switched the heading branch, the magnetometers'
    preference for δ ≈ 0 took it back at the next scoring, and the extended knee read 170-177°
    between switches (t ≥ 10 s RMSE 90.4° on 6fa41c1). Refuted once, they no longer pick it: the
    knee, never beyond 87°, no longer reads beyond 120° after 10 s. (What is left of the late error,
    4.9° since the simulator's soft tissue settles in a held pose, is a seated rest at 10-11 s
    read 15° low while sensor 2's heading still follows its misread field, before the drop at
    14.6 s: without magnetometers, or with them in the right axes, 0.6°.)"""
    rec, t, truth = _sim("knee_extension", 1)
    swapped = dataclasses.replace(rec, mag2=rec.mag2 @ AK8963.T)
    angle = process(swapped, seed=1).angle_deg
    assert np.abs(angle[t >= 10.0]).max() < 120.0
    assert _late_rmse(angle, t, truth) < 6.0


def test_after_the_drop_the_branch_is_scored_in_headings_no_magnetometer_set() -> None:
    """Squats, sensor 2's readings in AK8963 axes (dropped at 6.6 s on seed 2): until then its
    filter's north swung with every turn, and the relative-orientation fit and the branch evidence
    gathered in those headings kept the wrong branch for the rest of the recording (t ≥ 10 s RMSE
    39.8° on 2a85513). Forgotten at the drop, the branch is found again on new motion."""
    rec, t, truth = _sim("squats", 2)
    swapped = dataclasses.replace(rec, mag2=rec.mag2 @ AK8963.T)
    result = process(swapped, seed=2)
    assert "magnetometers ignored" in result.summary.magnetometer
    assert _late_rmse(result.angle_deg, t, truth) < 12.0


def test_online_and_batch_drop_the_magnetometers_on_the_same_sample() -> None:
    rec, _, _ = _sim("walking", 2)
    swapped = dataclasses.replace(rec, mag2=rec.mag2 @ AK8963.T).slice(0, 900)
    pipe, frames, batch = check_online_equals_batch(swapped, seed=2)
    flagged = [k for k, f in enumerate(frames) if "magnetometers_dropped" in f.events]
    assert len(flagged) == 1  # the sample on which they were dropped, for the session's event log
    assert pipe.summary().magnetometer == batch.summary.magnetometer
    assert "magnetometers ignored" in batch.summary.magnetometer


def test_real_readings_with_a_constant_offset_are_dropped(broad: tuple[np.ndarray, ...]) -> None:
    """A magnet in the strap or an uncalibrated hard iron: 15 µT (about a third of BROAD's 44 µT)."""
    gyr, mag, dt = broad
    check = MagFrameCheck()
    check.apply((gyr, gyr), (mag, mag + np.array([12.0, -8.0, 5.0])), dt)
    assert check.sc[1, M_STATUS] == INCONSISTENT
    assert "constant offset" in check.status()


def test_a_constant_offset_is_dropped_and_the_knee_reads_as_without_magnetometers() -> None:
    """Seated knee extensions, both sensors' readings offset by 27-29 µT (49 µT field): with the check
    off t ≥ 10 s read 91.1° (seed 0; 28.2° since session 22); dropped 1.5°, as without magnetometer
    (1.4°)."""
    rec, t, truth = _sim("knee_extension", 0)
    assert rec.mag1 is not None and rec.mag2 is not None
    offset = dataclasses.replace(
        rec, mag1=rec.mag1 + np.array([-20.0, 15.0, 10.0]), mag2=rec.mag2 + np.array([25.0, -10.0, 12.0])
    )
    on = process(offset, seed=0)
    off = process(offset, PipelineParams(check_magnetometer_frame=False), seed=0)
    ref = process(dataclasses.replace(rec, mag1=None, mag2=None), seed=0)
    assert "constant offset" in on.summary.magnetometer
    assert _late_rmse(on.angle_deg, t, truth) < _late_rmse(ref.angle_deg, t, truth) + 0.5
    assert _late_rmse(off.angle_deg, t, truth) > 10.0
