"""``pipeline.timebase``: host arrival stamps of bursts of samples, recognised and rebuilt."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline import KneePipeline, PipelineParams, process
from pipeline.simulate import SimParams, simulate
from pipeline.timebase import ArrivalClock, bridge_lost_samples, is_bursty, nominal_period
from tests.online_batch import check_online_equals_batch

T = 0.01


def arrival_stamps(t: np.ndarray, b: int) -> np.ndarray:
    """What a host receiving packets of ``b`` samples stamps: each packet's samples 0.1 ms apart, at
    the time its last sample was taken."""
    k = np.arange(t.shape[0])
    return t[np.minimum((k // b) * b + b - 1, t.shape[0] - 1)] + (k % b) * 1e-4


def test_bursts_are_recognised_and_jitter_or_drops_are_not() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(400) * T
    assert is_bursty(np.diff(arrival_stamps(t, 2)))
    assert is_bursty(np.diff(arrival_stamps(t, 8)))
    jitter = t + rng.uniform(-0.3, 0.3, t.shape) * T
    assert not is_bursty(np.diff(np.sort(jitter)))
    dropped = t[rng.random(t.shape) > 0.2]
    assert not is_bursty(np.diff(dropped))
    assert nominal_period(np.diff(dropped)) == pytest.approx(T)


def test_the_period_of_bursts_with_dropped_samples_is_the_sample_period() -> None:
    """The mean interval counts a dropped sample's time: 5 % drops read as a 5 % longer period."""
    rng = np.random.default_rng(1)
    t = (np.arange(2000) * T)[rng.random(2000) > 0.05]
    dt = np.diff(arrival_stamps(t, 4))
    assert np.mean(dt) > 1.04 * T
    assert nominal_period(dt) == pytest.approx(T, rel=1e-6)


@pytest.mark.parametrize("b", [2, 4, 8])
def test_burst_stamps_are_rebuilt_to_the_sample_times(b: int) -> None:
    t = 3.0 + np.arange(600) * T
    rebuilt = ArrivalClock(T).times(arrival_stamps(t, b))
    # after the first burst: every sample within 2 ms of when it was taken (a constant lag would not
    # matter; there is none beyond the stamps' own 0.1 ms spacing and the chain's 1 % drift)
    np.testing.assert_allclose(rebuilt[b:], t[b:], atol=2e-3)
    assert np.all(np.diff(rebuilt) > 0)


def test_the_clock_catches_up_after_a_dropped_sample_and_after_a_pause() -> None:
    t = np.arange(500) * T
    t = np.delete(t, 41)  # one sample lost before its packet was filled
    t[252:] += 2.0  # the stream stops for 2 s (after a burst)
    stamps = arrival_stamps(t, 4)
    rebuilt = ArrivalClock(T).times(stamps)
    err = rebuilt - t
    assert np.all(np.abs(err[4:40]) < 1e-3)
    # a period behind, caught up by the 1 % drift within a second
    assert np.abs(err[40:252]).max() < T + 1e-3
    assert np.all(np.abs(err[150:252]) < 1e-3)
    # a pause counts as whole lost bursts, then the drift again (a 2 s pause is not a whole number of
    # bursts: nothing says where in a burst's length the stream resumed)
    assert np.abs(err[252:]).max() < 2 * T
    assert np.abs(err[-1]) < 1e-3


def test_bursts_with_fewer_samples_than_usual_lost_samples_inside() -> None:
    """A link that sends what it has every 40 ms: a sample lost inside leaves a burst of 3."""
    t = np.arange(400) * T
    lost = np.array([101, 202, 303])
    stamps = np.delete(arrival_stamps(t, 4), lost)
    err = ArrivalClock(T).times(stamps) - np.delete(t, lost)
    assert np.all(np.abs(err[4:]) < T + 1e-3)
    assert np.mean(np.abs(err[4:]) < 1e-3) > 0.97


def test_the_clock_does_not_follow_the_links_latency_jitter() -> None:
    """Packets arriving 0-15 ms late at random: the rebuilt intervals stay within a tenth of a period
    of the true ones for nearly every sample (the stamps' own intervals are off by up to 1.5 periods)."""
    t = np.arange(2000) * T
    late = np.random.default_rng(8).uniform(0.0, 0.015, 500)[np.arange(2000) // 4]
    rebuilt = ArrivalClock(T).times(arrival_stamps(t, 4) + late)
    assert np.mean(np.abs(np.diff(rebuilt)[100:] - T) < 0.1 * T) > 0.95


def test_whole_lost_packets_are_skipped_at_once() -> None:
    """A link that loses 5 % of its 4-sample packets: the rebuilt times stay within a millisecond
    except for the four samples after a packet lost before the chain knew a burst's length."""
    rng = np.random.default_rng(7)
    t = np.arange(2000) * T
    packet = np.arange(2000) // 4
    keep = (rng.random(500) >= 0.05)[packet]
    keep[:40] = True
    stamps = arrival_stamps(np.arange(2000) * T, 4)[keep]
    err = ArrivalClock(T).times(stamps) - t[keep]
    assert np.mean(np.abs(err[8:]) < 1e-3) > 0.999


def test_the_clock_carries_its_state_across_chunks() -> None:
    t = np.arange(300) * T
    stamps = arrival_stamps(np.delete(t, [17, 95]), 4)
    whole = ArrivalClock(T).times(stamps)
    clock = ArrivalClock(T)
    chunked = np.concatenate([clock.times(stamps[a : a + 37]) for a in range(0, stamps.shape[0], 37)])
    np.testing.assert_array_equal(whole, chunked)


def test_host_stamped_bursts_give_the_angle_of_sample_stamps() -> None:
    """Walking stamped by a host that gets packets of 4 samples: integrating the stamps' intervals
    cost 2.1-6.5° (t ≥ 10 s, BENCHMARKS.md session 13); rebuilt, the angle is that of the true times."""
    sim = simulate(SimParams(exercise="walking", duration_s=20.0), np.random.default_rng(2))
    bursty = dataclasses.replace(sim.recording, t=arrival_stamps(sim.recording.t, 4))
    late = sim.truth.t >= 10.0
    result = process(bursty, seed=2)
    rebuilt = result.angle_deg
    assert "arrival stamps of packets: sample times rebuilt at 100 Hz" in result.summary.timestamps
    as_stamped = process(bursty, PipelineParams(timestamps="sample"), seed=2).angle_deg
    exact = process(sim.recording, seed=2).angle_deg

    def rmse(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean((a[late] - sim.truth.angle_deg[late]) ** 2)))

    assert rmse(as_stamped) > 1.5
    assert rmse(rebuilt) < rmse(exact) + 0.1


def test_online_equals_batch_on_host_stamped_bursts() -> None:
    sim = simulate(SimParams(exercise="squats", duration_s=8.0), np.random.default_rng(3))
    rec = dataclasses.replace(sim.recording, t=arrival_stamps(sim.recording.t, 4))
    _, _, batch = check_online_equals_batch(rec, seed=3, chunk_size=101)
    np.testing.assert_array_equal(batch.t, rec.t)  # rows keep their stamps


def test_online_without_a_rate_learns_the_bursts_from_the_first_intervals() -> None:
    """A live source that does not say its rate: the first intervals decide, as for the rate (the
    samples before are integrated as stamped: 0.9° against 2.1° as stamped throughout, 0.4° batch)."""
    sim = simulate(SimParams(exercise="walking", duration_s=20.0), np.random.default_rng(6))
    rec = dataclasses.replace(sim.recording, t=arrival_stamps(sim.recording.t, 4))
    late = sim.truth.t >= 10.0
    rmse = {}
    for stamps in ("auto", "sample"):
        pipe = KneePipeline(PipelineParams(timestamps=stamps), rng=np.random.default_rng(6))
        angle = np.array([pipe.update(rec.sample(k)).angle_deg for k in range(len(rec))])
        rmse[stamps] = float(np.sqrt(np.mean((angle[late] - sim.truth.angle_deg[late]) ** 2)))
    assert rmse["auto"] < 1.3 < 1.8 < rmse["sample"]


def test_lost_samples_are_bridged_with_their_neighbours_rate() -> None:
    gyr = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [5.0, 0.0, -2.0]])
    dt = np.array([0.01, 0.03, 0.016])  # two samples lost before the second; the third only jittered
    out = bridge_lost_samples(gyr, dt, np.zeros(3), T, 0.3)
    # the second covers 0.03 s: 0.02 s interpolated between 1 and 3 rad/s (mean 2), then 0.01 s at 3
    np.testing.assert_allclose(out[1], [(2.0 * 0.02 + 3.0 * 0.01) / 0.03, 0.0, 0.0])
    np.testing.assert_array_equal(out[[0, 2]], gyr[[0, 2]])
    # the first row has no previous rate to interpolate from, and a gap is not bridged
    np.testing.assert_array_equal(bridge_lost_samples(gyr, np.array([0.03, 0.5, 0.01]), None, T, 0.3), gyr)


@pytest.mark.parametrize("seed", [1, 4])
def test_walking_without_magnetometers_through_lost_packets(seed: int) -> None:
    """A radio losing 5 % of its 4-sample packets, true stamps: up to 130 ms lost at once. Restarting
    the orientation filters after 0.1 s lost the heading there (t ≥ 10 s: 27.3° on seed 1, 3.0° on
    seed 4 at d905e00; bridged, 1.2° and 1.7°)."""
    params = SimParams(exercise="walking", duration_s=20.0, magnetometer=False)
    sim = simulate(params, np.random.default_rng(seed))
    rng = np.random.default_rng(100 + seed)
    packet = np.arange(len(sim.recording)) // 4
    keep = (rng.random(packet[-1] + 1) >= 0.05)[packet]
    keep[:200] = True
    rec = sim.recording.rows(keep)
    err = process(rec, seed=seed).angle_deg - sim.truth.angle_deg[keep]
    late = sim.truth.t[keep] >= 10.0
    assert float(np.sqrt(np.mean(err[late] ** 2))) < 2.5


def test_online_equals_batch_through_lost_samples() -> None:
    sim = simulate(SimParams(exercise="walking", duration_s=6.0), np.random.default_rng(5))
    keep = np.random.default_rng(6).random(len(sim.recording)) >= 0.1
    keep[:3] = True
    rec = sim.recording.rows(keep)
    check_online_equals_batch(rec, seed=5, chunk_size=57)
