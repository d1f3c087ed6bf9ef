"""Gyroscope offsets beyond the filters' own bias limit (pipeline.gyro_offset), alone and in the pipeline."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline import PipelineParams, process
from pipeline.gyro_offset import StillSecondOffsets
from pipeline.knee import pipeline_for
from pipeline.orientation.aqua import AquaFilter
from pipeline.orientation.vqf_filter import VqfFilter
from pipeline.recording import Recording
from pipeline.simulate import SimParams, simulate
from tests.online_batch import check_online_equals_batch

#: a gyroscope offset per sensor (rad/s): 4-5°/s on some axes, beyond VQF's 2°/s clip
OFFSET = np.radians([[4.0, -2.5, 1.0], [-1.0, 3.0, -4.5]])


def with_offset(rec: Recording, offset: np.ndarray = OFFSET) -> Recording:
    return dataclasses.replace(rec, gyr1=rec.gyr1 + offset[0], gyr2=rec.gyr2 + offset[1])


def still_rows(n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    t = np.arange(n) * 0.01
    g1 = OFFSET[0] + rng.normal(0.0, 0.005, (n, 3))
    g2 = OFFSET[1] + rng.normal(0.0, 0.005, (n, 3))
    a = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0.0, 0.05, (n, 3))
    return t, g1, g2, a, a.copy()


def test_the_first_still_second_gives_each_gyroscopes_mean_rate() -> None:
    t, g1, g2, a1, a2 = still_rows(300, np.random.default_rng(0))
    g1[:50] += 1.0  # moving at first: the still second starts at row 50
    det = StillSecondOffsets(1.0, 0.15, 0.6)
    k = det.observe(t, g1, g2, a1, a2)
    assert k == 150  # t = 1.5 s is 1.0 s after the still run began
    assert det.mean is not None
    np.testing.assert_allclose(det.mean[0], g1[50:151].mean(axis=0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(det.mean, OFFSET, atol=math.radians(0.1))
    assert det.beyond() == [0, 1]
    assert "sensor 1 (+4.0, -2.5, +1.0) deg/s" in det.status()
    assert det.observe(t, g1, g2, a1, a2) is None  # decided once


def test_blocks_and_single_rows_decide_on_the_same_row_with_the_same_means() -> None:
    t, g1, g2, a1, a2 = still_rows(400, np.random.default_rng(1))
    g2[30:35] += 0.5  # a short movement breaks the first run
    whole = StillSecondOffsets(1.0, 0.15, 0.6)
    k_whole = whole.observe(t, g1, g2, a1, a2)
    rows = StillSecondOffsets(1.0, 0.15, 0.6)
    k_rows = next(
        i
        for i in range(400)
        if rows.observe(t[i : i + 1], g1[i : i + 1], g2[i : i + 1], a1[i : i + 1], a2[i : i + 1]) is not None
    )
    chunks = StillSecondOffsets(1.0, 0.15, 0.6)
    k_chunks = None
    for s in range(0, 400, 37):
        k = chunks.observe(t[s : s + 37], g1[s : s + 37], g2[s : s + 37], a1[s : s + 37], a2[s : s + 37])
        if k is not None:
            k_chunks = s + k
            break
    assert k_whole == k_rows == k_chunks == 135
    assert whole.mean is not None and rows.mean is not None and chunks.mean is not None
    np.testing.assert_array_equal(whole.mean, rows.mean)
    np.testing.assert_array_equal(chunks.mean, rows.mean)


def test_a_small_offset_is_left_to_the_filters() -> None:
    t, g1, g2, a1, a2 = still_rows(200, np.random.default_rng(2))
    det = StillSecondOffsets(1.0, 0.15, 0.6)
    det.observe(t, g1 - OFFSET[0] + 0.01, g2 - OFFSET[1] - 0.01, a1, a2)  # 0.6°/s
    assert det.decided and det.beyond() == [] and det.status() == ""


@pytest.mark.parametrize("make", [lambda: VqfFilter(rate_hz=100.0), lambda: AquaFilter(rate_hz=100.0)])
def test_a_widened_filter_estimates_an_offset_beyond_2_deg_per_s(make) -> None:  # type: ignore[no-untyped-def]
    _t, g1, _g2, a1, _a2 = still_rows(1000, np.random.default_rng(3))
    plain, wide = make(), make()
    plain.update_batch(g1[:100], a1[:100], None, 0.01)
    wide.update_batch(g1[:100], a1[:100], None, 0.01)
    wide.widen_bias(g1[:100].mean(axis=0), 8.0)
    plain.update_batch(g1[100:], a1[100:], None, 0.01)
    wide.update_batch(g1[100:], a1[100:], None, 0.01)
    assert np.abs(plain.bias).max() <= math.radians(2.0) + 1e-12  # clipped at the default limit
    np.testing.assert_allclose(wide.bias, OFFSET[0], atol=math.radians(0.2))


@pytest.fixture(scope="module")
def extension() -> tuple[Recording, np.ndarray, np.ndarray]:
    params = SimParams(exercise="knee_extension", magnetometer=False, gyro_bias_rad_s=0.0)
    sim = simulate(params, np.random.default_rng(1))
    return with_offset(sim.recording), sim.truth.t, sim.truth.angle_deg


def test_seated_extensions_with_large_gyro_offsets_read_right(extension) -> None:  # type: ignore[no-untyped-def]
    rec, t, truth = extension
    late = t >= 10.0
    on = process(rec, seed=0)
    off = process(rec, PipelineParams(check_gyro_offset=False), seed=0)
    rmse_on = float(np.sqrt(np.mean((on.angle_deg - truth)[late] ** 2)))
    rmse_off = float(np.sqrt(np.mean((off.angle_deg - truth)[late] ** 2)))
    assert rmse_on < 2.0, rmse_on
    assert rmse_off > 2.0 * rmse_on, (rmse_off, rmse_on)  # the offsets do matter here
    # both sensors named (the means over the first still second hold the leg's slight sway too)
    assert on.summary.gyro_offset.startswith("sensor 1 (+4.0, -2.5, +1.0) deg/s; sensor 2 (")
    assert off.summary.gyro_offset == ""


def test_online_equals_batch_with_a_widened_filter(extension) -> None:  # type: ignore[no-untyped-def]
    rec, _t, _truth = extension
    rec = rec.slice(0, 800)
    _, _, batch = check_online_equals_batch(rec, seed=3, chunk_size=61)
    assert batch.summary.gyro_offset != ""


def test_offsets_within_the_filters_reach_change_nothing() -> None:
    sim = simulate(SimParams(exercise="squats", duration_s=15.0), np.random.default_rng(0))
    on = process(sim.recording, seed=0)
    off = process(sim.recording, PipelineParams(check_gyro_offset=False), seed=0)
    assert on.summary.gyro_offset == ""
    np.testing.assert_array_equal(on.angle_deg, off.angle_deg)


def test_a_gap_restarts_the_filters_with_the_offset_kept(extension) -> None:  # type: ignore[no-untyped-def]
    rec, _t, _truth = extension
    rec = rec.slice(0, 900)
    t = rec.t.copy()
    t[600:] += 0.5  # a 0.5 s gap: the orientation filters restart there
    rec = dataclasses.replace(rec, t=t)
    pipe = pipeline_for(rec, seed=0)
    for k in range(601):
        pipe.update(rec.sample(k))
    off = pipe._gyro_off
    assert off is not None and off.mean is not None and off.beyond() == [0, 1]
    # right after the restart each filter starts again from the offset, not from zero
    for k in range(2):
        np.testing.assert_allclose(pipe._filters[k].bias, off.mean[k], atol=math.radians(0.1))
    online = [pipe.update(rec.sample(k)).angle_deg for k in range(601, 900)]
    np.testing.assert_array_equal(online, process(rec, seed=0).angle_deg[601:])
