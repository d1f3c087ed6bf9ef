"""``pipeline.jitter_clock``: stamps that scatter about a regular sample clock, told from irregular
sampling by the gyroscopes, and the clock rebuilt from them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline import KneePipeline, PipelineParams, process
from pipeline.jitter_clock import (
    MAX_TEST_S,
    ClockTest,
    JitterClock,
    stamp_regression,
    stamps_scatter_about_a_clock,
)
from pipeline.knee import recording_params
from pipeline.recording import Recording
from pipeline.simulate import SimParams, Simulation, simulate
from tests.online_batch import check_online_equals_batch

T = 0.01


def scattered(rec: Recording, share: float, seed: int) -> Recording:
    """The recording with each stamp moved by up to ± ``share`` of the period (the samples stay where
    they were taken: a host or microcontroller stamping them as it reads them)."""
    rng = np.random.default_rng(1000 + seed)
    period = float(np.median(np.diff(rec.t)))
    return dataclasses.replace(rec, t=rec.t + rng.uniform(-share, share, len(rec)) * period)


def walk(seed: int, **kw: object) -> Simulation:
    return simulate(SimParams(exercise="walking", duration_s=30.0, **kw), np.random.default_rng(seed))  # type: ignore[arg-type]


def test_the_clock_follows_the_sample_times_not_the_scatter() -> None:
    rng = np.random.default_rng(0)
    t = 5.0 + np.arange(3000) * T
    stamps = t + rng.uniform(-0.3, 0.3, t.shape) * T
    rebuilt = JitterClock(T * 1.004).times(stamps)  # a period 0.4 % off, as a median can be
    assert np.all(np.diff(rebuilt) > 0)
    late = slice(500, None)
    # every interval within 1 % of the period (the stamps' are up to 60 % off), every time within 10 %
    assert float(np.max(np.abs(np.diff(rebuilt[late]) - T))) < 0.01 * T
    assert float(np.max(np.abs(rebuilt[late] - t[late]))) < 0.1 * T
    assert float(np.std(stamps[late] - t[late])) > 0.15 * T


def test_the_clock_steps_over_lost_samples_and_restarts_after_a_gap() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(1000) * T
    t[600:] += 2.0  # the stream stops for 2 s
    keep = np.ones(t.shape, dtype=bool)
    keep[[100, 101, 300]] = False  # lost samples
    t = t[keep]
    stamps = t + rng.uniform(-0.2, 0.2, t.shape) * T
    clock = JitterClock(T)
    rebuilt = np.concatenate([clock.times(stamps[:250]), clock.times(stamps[250:])])  # in two chunks
    np.testing.assert_array_equal(rebuilt, JitterClock(T).times(stamps))
    np.testing.assert_allclose(rebuilt[50:], t[50:], atol=0.12 * T)


def test_scattered_stamps_are_told_from_irregular_sampling() -> None:
    """The simulator's irregular sampling takes each sample at a jittered time (stamped right);
    scattered stamps keep the samples on the regular clock."""
    irregular = walk(0, rate_hz=40.0, irregular_dt=True).recording
    on_clock = scattered(walk(0, rate_hz=40.0).recording, 0.15, 0)
    period = 1.0 / 40.0
    b_irr, se_irr, scatter_irr = stamp_regression(irregular.t, (irregular.gyr1, irregular.gyr2), period)
    b_clk, se_clk, scatter_clk = stamp_regression(on_clock.t, (on_clock.gyr1, on_clock.gyr2), period)
    assert scatter_irr > 0.1 and scatter_clk > 0.05  # both scatter; the stamps alone cannot tell
    assert b_irr == pytest.approx(1.0, abs=0.1) and se_irr < 0.05
    assert b_clk == pytest.approx(0.0, abs=0.1) and se_clk < 0.1
    assert not stamps_scatter_about_a_clock(irregular.t, (irregular.gyr1, irregular.gyr2), period)
    assert stamps_scatter_about_a_clock(on_clock.t, (on_clock.gyr1, on_clock.gyr2), period)
    assert recording_params(irregular).timestamps == "sample"
    assert recording_params(on_clock).timestamps == "jittered"
    regular = walk(0).recording
    assert recording_params(regular).timestamps == "sample"


def test_scattered_stamps_give_the_angle_of_the_sample_times() -> None:
    """Walking at 40 Hz stamped within ±15 % of the period: 1.07° integrated as stamped."""
    sim = walk(0, rate_hz=40.0)
    rec = scattered(sim.recording, 0.15, 0)

    def rmse(r: Recording, params: PipelineParams) -> float:
        e = process(r, params, seed=0).angle_deg - sim.truth.angle_deg
        return float(np.sqrt(np.mean((e - e.mean()) ** 2)))

    summary = process(rec, seed=0).summary
    assert "scattered about a 40 Hz sample clock" in summary.timestamps
    assert any(line.startswith("timestamps") for line in summary.lines())
    assert process(sim.recording, seed=0).summary.timestamps == ""
    as_stamped = rmse(rec, PipelineParams(timestamps="sample"))
    rebuilt = rmse(rec, PipelineParams())
    true_times = rmse(sim.recording, PipelineParams())
    assert as_stamped > 0.8
    assert rebuilt < 0.4 and rebuilt < true_times + 0.1, (rebuilt, true_times)


def test_online_equals_batch_on_scattered_stamps() -> None:
    rec = scattered(
        simulate(
            SimParams(exercise="walking", duration_s=12.0, rate_hz=40.0), np.random.default_rng(2)
        ).recording,
        0.2,
        2,
    )
    pipe, _, _ = check_online_equals_batch(rec, seed=3)
    assert pipe.params.timestamps == "jittered"


def test_online_without_a_rate_finds_the_clock_as_the_evidence_comes() -> None:
    """A live stream that says neither its rate nor its kind of stamps: the test runs from the
    measured rate on and switches to the clock at the row it decides on, per sample and in blocks
    of any size alike."""
    sim = walk(1, rate_hz=40.0)
    rec = scattered(sim.recording, 0.15, 1)
    online = KneePipeline(PipelineParams(), rng=np.random.default_rng(4))
    angles = np.array([online.update(rec.sample(k)).angle_deg for k in range(len(rec))])
    assert isinstance(online._clock, JitterClock)
    for block in (5, 333):
        batch = KneePipeline(PipelineParams(), rng=np.random.default_rng(4))
        parts = [
            batch.process_block(rec.slice(s, min(len(rec), s + block))) for s in range(0, len(rec), block)
        ]
        np.testing.assert_array_equal(np.concatenate([p.angle_deg for p in parts]), angles)
    late = sim.truth.t >= 10.0
    e = angles[late] - sim.truth.angle_deg[late]
    assert float(np.sqrt(np.mean((e - e.mean()) ** 2))) < 0.5
    as_stamped = KneePipeline(PipelineParams(timestamps="sample"), rng=np.random.default_rng(4))
    e = (
        np.array([as_stamped.update(rec.sample(k)).angle_deg for k in range(len(rec))])[late]
        - sim.truth.angle_deg[late]
    )
    assert float(np.sqrt(np.mean((e - e.mean()) ** 2))) > 0.7


def test_online_the_test_leaves_irregular_samples_and_still_starts_alone() -> None:
    """Sampled irregularly (stamped right), and standing still first: the test gives up without
    a clock. (On the noise of a still start alone, β reads about 0: rates that change by less than
    MIN_RATE_CHANGE do not count.)"""
    rec = walk(0, irregular_dt=True).recording
    pipe = KneePipeline(PipelineParams(), rng=np.random.default_rng(0))
    for k in range(len(rec)):
        pipe.update(rec.sample(k))
    assert pipe._clock is None and pipe._clock_test is None
    test = ClockTest(0.01)
    still = simulate(
        SimParams(exercise="walking", duration_s=30.0, stand_still_s=25.0), np.random.default_rng(0)
    ).recording
    still = scattered(still, 0.0, 0)
    _, hit = test.observe(still.t[:2400], still.gyr1[:2400], still.gyr2[:2400])
    assert hit is None and not test.decided
    # a stream that stays still gives no evidence; the test stops after MAX_TEST_S all the same
    rng = np.random.default_rng(3)
    n = int(MAX_TEST_S / 0.01) + 10
    stamps = 24.0 + np.arange(n) * 0.01 + rng.uniform(-0.002, 0.002, n)
    _, hit = test.observe(stamps, rng.normal(0.0, 0.003, (n, 3)), rng.normal(0.0, 0.003, (n, 3)))
    assert hit is None and test.decided
