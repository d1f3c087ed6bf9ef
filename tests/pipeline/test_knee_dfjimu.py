"""The whole pipeline on the real hinge excerpt (tests/data/dfjimu): online == batch, seeds, accuracy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline import KneePipeline, PipelineParams, process
from pipeline.recording import read_csv
from tests.online_batch import check_online_equals_batch, run_online

DATA = Path(__file__).resolve().parents[1] / "data" / "dfjimu"
REC = DATA / "data_1D_02.first20s.csv"
GT = DATA / "data_1D_02.gt.first20s.csv"


@pytest.fixture(scope="module")
def recording():  # type: ignore[no-untyped-def]
    return read_csv(REC)


def _rmse_after_offset(est: np.ndarray, ref: np.ndarray) -> float:
    best = np.inf
    for sign in (1.0, -1.0):
        for lag in range(0, 3):
            e = sign * est[lag:] - ref[: ref.size - lag]
            e = (e + 180.0) % 360.0 - 180.0
            best = min(best, float(np.sqrt(np.mean((e - e.mean()) ** 2))))
    return best


def test_online_equals_batch(recording) -> None:  # type: ignore[no-untyped-def]
    rec = recording.slice(0, 600)
    _, frames, batch = check_online_equals_batch(rec, seed=7, chunk_size=97)
    np.testing.assert_array_equal(np.array([f.j1 for f in frames]), batch.j1)
    np.testing.assert_array_equal(np.array([f.axis_spread_deg for f in frames]), batch.axis_spread_deg)


def test_same_seed_same_numbers_other_seed_other_cloud(recording) -> None:  # type: ignore[no-untyped-def]
    rec = recording.slice(0, 400)
    a = process(rec, seed=1)
    b = process(rec, seed=1)
    c = process(rec, seed=2)
    np.testing.assert_array_equal(a.angle_deg, b.angle_deg)
    assert not np.array_equal(a.j1, c.j1)


def test_real_hinge_accuracy_after_convergence(recording) -> None:  # type: ignore[no-untyped-def]
    """Trial 02, t >= 10 s: the axis is +y in both frames; the angle within 2° RMSE (measured ~0.8°)."""
    result = process(recording, seed=0)
    gt = np.loadtxt(GT, delimiter=",", skiprows=1)
    rows = np.searchsorted(result.t, gt[:, 0])
    late = gt[:, 0] >= 10.0
    rmse = _rmse_after_offset(result.angle_deg[rows[late]], gt[late, 1])
    assert rmse < 2.0
    assert result.converged[-1]
    for j in (result.j1[-1], result.j2[-1]):
        assert np.degrees(np.arccos(abs(j[1]))) < 3.0
    # signed consistently: the axis is the same physical direction in both frames (frames nearly aligned)
    assert result.j1[-1] @ result.j2[-1] > 0.9


def test_real_hinge_with_lost_packets(recording) -> None:  # type: ignore[no-untyped-def]
    """5 % of the rows dropped at random, true times kept: each remaining interval is integrated, so
    t >= 10 s stays within 2° (measured 1.2°; 6.4° when VQF integrated its nominal step, 11e5ff6)."""
    keep = np.random.default_rng(302).random(len(recording)) >= 0.05
    keep[0] = True
    result = process(recording.rows(keep), seed=0)
    gt = np.loadtxt(GT, delimiter=",", skiprows=1)
    late = result.t >= 10.0
    truth = np.interp(result.t, gt[:, 0], gt[:, 1])
    rmse = _rmse_after_offset(result.angle_deg[late], truth[late])
    assert late.any() and rmse < 2.0, rmse


def test_an_interval_that_lost_samples_is_integrated_whole(recording) -> None:  # type: ignore[no-untyped-def]
    """The three rows before the fastest one after 10 s lost (80 ms, 6.4 rad/s): the angle stage
    integrates the whole interval, as the orientation filters do, so the rows after it read as with
    every row (measured 0.8°; capped at a 50 ms step, 7.9° low)."""
    full = process(recording, seed=0)
    rate = np.linalg.norm(recording.gyr2 - recording.gyr1, axis=1)
    late = np.flatnonzero(recording.t >= 10.0)
    k = int(late[np.argmax(rate[late])])
    keep = np.ones(len(recording), dtype=bool)
    keep[k - 3 : k] = False
    lost = process(recording.rows(keep), seed=0)
    after = np.flatnonzero(keep)[k - 3 : k + 7]  # rows k..k+9 of the recording
    assert after[0] == k
    diff = lost.angle_deg[k - 3 : k + 7] - full.angle_deg[after]
    assert np.abs(diff).max() < 2.0, diff


def test_a_live_stream_that_does_not_say_its_rate_starts_as_well_as_the_file(recording) -> None:  # type: ignore[no-untyped-def]
    """Online at the nominal 100 Hz, the 50 Hz rig's rate is measured after 64 intervals (1.3 s,
    motion started at 1 s): the filters take the measured rate's time constants and keep their
    orientations. First 10 s within 0.5° of the batch run's (2.30° against 2.28°; restarting the
    filters there lost both headings mid-motion: 3.77°)."""
    from pipeline.validation import compare_angles

    gt = np.loadtxt(GT, delimiter=",", skiprows=1)
    first = np.where(gt[:, 0] < 10.0, gt[:, 1], np.nan)
    pipe = KneePipeline(PipelineParams(), rng=np.random.default_rng(0))
    live = np.array([pipe.update(recording.sample(k)).angle_deg for k in range(len(recording))])
    assert pipe.rate_hz == pytest.approx(50.0)
    batch = process(recording, seed=0)
    rmse_live = compare_angles(recording.t, live, gt[:, 0], first).rmse_deg
    rmse_batch = compare_angles(batch.t, batch.angle_deg, gt[:, 0], first).rmse_deg
    assert rmse_live < rmse_batch + 0.5, (rmse_live, rmse_batch)


def test_frames_and_summary(recording) -> None:  # type: ignore[no-untyped-def]
    rec = recording.slice(0, 700)
    pipe = KneePipeline(PipelineParams(rate_hz=rec.rate_hz), rng=np.random.default_rng(0))
    frames = run_online(pipe, rec)
    assert frames[0].events and "zero_pose_set" in frames[0].events
    assert any("axis_converged" in f.events for f in frames)
    cloud = pipe.particle_cloud(max_count=64)
    assert cloud.j1.shape == (64, 3) and cloud.weight.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(np.linalg.norm(cloud.j2, axis=1), 1.0)
    s = pipe.summary()
    assert s.n_samples == 700 and s.rom_range_deg > 30
    assert len(s.lines()) == 8
    pipe.reset_axis()
    assert pipe.summary().reinitialisations == 1
    with pytest.raises(ValueError, match="time must increase"):
        pipe.update(rec.sample(10))


def test_a_gap_in_the_data_is_not_integrated_as_motion(recording) -> None:  # type: ignore[no-untyped-def]
    """5 s of missing samples in the middle: the angle afterwards is still right (no 5 s gyro step)."""
    from dataclasses import replace as dc_replace

    gt = np.loadtxt(GT, delimiter=",", skiprows=1)
    keep = (recording.t < 12.0) | (recording.t >= 14.0)
    idx = np.flatnonzero(keep)
    rec = dc_replace(
        recording,
        t=recording.t[idx],
        gyr1=recording.gyr1[idx],
        acc1=recording.acc1[idx],
        gyr2=recording.gyr2[idx],
        acc2=recording.acc2[idx],
    )
    result = process(rec, seed=0)
    after = rec.t >= 15.0
    rows = np.searchsorted(gt[:, 0], rec.t[after])
    assert _rmse_after_offset(result.angle_deg[after], gt[rows, 1]) < 3.0


def test_online_equals_batch_across_a_gap(recording) -> None:  # type: ignore[no-untyped-def]
    idx = np.flatnonzero((recording.t < 4.0) | (recording.t >= 5.0))[:400]
    rec = recording.__class__(
        t=recording.t[idx], gyr1=recording.gyr1[idx], acc1=recording.acc1[idx],
        gyr2=recording.gyr2[idx], acc2=recording.acc2[idx],
    )  # fmt: skip
    check_online_equals_batch(rec, seed=5)


def test_angle_holds_at_rest_with_a_vertical_axis() -> None:
    """Trial 05, t = 155-190 s: the rig rests on its side for 13 s with the hinge axis near the vertical.

    The hinge then says nothing about the relative heading δ, and the angle about a vertical axis is
    the relative heading itself. With a time-based low-pass, δ followed the near-vertical axis's
    noisy heading and the angle drifted 33° while the rig stood still (after the fix: 3.1°; the
    optical reference moves 1.0° in the same window; what remains is the 6D filters' heading drift).
    """
    rec = read_csv(DATA / "data_1D_05.rows7750-9499.csv")
    gt = np.loadtxt(DATA / "data_1D_05.gt.rows7750-9499.csv", delimiter=",", skiprows=1)
    result = process(rec, seed=0)
    np.testing.assert_allclose(result.t, gt[:, 0])
    rest = (result.t >= 170.0) & (result.t <= 181.5)
    assert result.converged[rest].all()
    assert np.ptp(gt[rest, 1]) < 1.5
    assert np.ptp(result.angle_deg[rest]) < 6.0


def test_real_hinge_start_up_within_the_first_10_s(recording) -> None:  # type: ignore[no-untyped-def]
    """Trial 02's first 10 s alone, start-up included (what a 10 s recording scores), seeds 0-7:
    mean RMSE < 2.7° (3.03° on 83d55eb, 2.45° now). On trial 03 (seed 2), 0.3 s into the motion,
    the cloud sat 55° off the axis in another mode while the relative-orientation fit over the same
    data was 4° off; that fit is now offered to the cloud every 0.1 s from then, not after 0.5 s."""
    gt = np.loadtxt(GT, delimiter=",", skiprows=1)
    first = recording.slice(0, int(np.searchsorted(recording.t, 10.0)))
    rmse = []
    for seed in range(8):
        result = process(first, seed=seed)
        rmse.append(_rmse_after_offset(result.angle_deg, np.interp(result.t, gt[:, 0], gt[:, 1])))
    assert float(np.mean(rmse)) < 2.7, rmse
