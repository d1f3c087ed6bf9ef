"""Irregular time: the orientation filters integrate each recorded interval, whatever the nominal rate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline import KneePipeline, PipelineParams, process
from pipeline.simulate import SimParams, simulate


@pytest.mark.slow
def test_dropped_samples_do_not_cost_the_angle() -> None:
    """5 % of the rows of a walking recording removed at random (true times kept): the orientation
    filters integrate each remaining interval, so the angle stays as good as with every row."""
    sim = simulate(SimParams(exercise="walking", duration_s=30.0), np.random.default_rng(0))
    rec, truth = sim.recording, sim.truth
    keep = np.random.default_rng(200).random(len(rec.t)) > 0.05
    keep[0] = True
    dropped = rec.rows(keep)
    r = process(dropped, seed=0)
    late = truth.t[keep] >= 10.0
    e = r.angle_deg[late] - truth.angle_deg[keep][late]
    rmse = float(np.sqrt(np.mean((e - e.mean()) ** 2)))
    assert rmse < 1.5, rmse


def test_a_live_stream_at_another_rate_than_the_nominal_one() -> None:
    """The server's pipeline starts at the nominal 100 Hz; a 40 Hz stream (a serial bridge that does
    not say its rate) must still integrate 25 ms per sample, not 10 ms (VQF's fixed Ts)."""
    sim = simulate(SimParams(exercise="squats", rate_hz=40.0, duration_s=30.0), np.random.default_rng(0))
    rec, truth = sim.recording, sim.truth
    pipe = KneePipeline(PipelineParams(), rng=np.random.default_rng(0))
    assert pipe.rate_hz == 100.0
    angle = np.array([pipe.update(rec.sample(k)).angle_deg for k in range(len(rec))])
    late = truth.t >= 10.0
    e = angle[late] - truth.angle_deg[late]
    rmse = float(np.sqrt(np.mean((e - e.mean()) ** 2)))
    assert rmse < 2.0, rmse


def test_an_unknown_rate_is_measured_online_and_in_blocks_alike() -> None:
    """Without ``rate_hz`` the pipeline measures the rate over its first intervals and restarts its
    orientation filters at it; per-sample updates and blocks of any size give the same numbers."""
    sim = simulate(SimParams(exercise="squats", rate_hz=40.0, duration_s=12.0), np.random.default_rng(3))
    rec = sim.recording
    online = KneePipeline(PipelineParams(), rng=np.random.default_rng(5))
    angles = np.array([online.update(rec.sample(k)).angle_deg for k in range(len(rec))])
    assert online.rate_hz == pytest.approx(40.0)
    for block in (7, 64, 1000):
        batch = KneePipeline(PipelineParams(), rng=np.random.default_rng(5))
        parts = [
            batch.process_block(rec.slice(s, min(len(rec), s + block))) for s in range(0, len(rec), block)
        ]
        np.testing.assert_array_equal(np.concatenate([p.angle_deg for p in parts]), angles)
        assert batch.rate_hz == pytest.approx(40.0)


def test_the_clock_origin_does_not_change_the_angle() -> None:
    """A recording stamped with the Unix time (or a device's uptime) is the same recording: the
    automatic zero pose looks for the still period within seconds of the *first sample*. It looked
    within 5 s of t = 0, so such a file took its zero from the first sample alone (raw RMSE
    t >= 10 s 0.07° -> 0.34° for this one on 7d885f6)."""
    sim = simulate(
        SimParams(exercise="squats", magnetometer=False, duration_s=30.0), np.random.default_rng(0)
    )
    rec, truth = sim.recording, sim.truth
    late = truth.t >= 10.0
    angles = []
    for origin in (0.0, 1.7e9):
        r = process(dataclasses.replace(rec, t=rec.t + origin), seed=0)
        raw = float(np.sqrt(np.mean((r.angle_deg[late] - truth.angle_deg[late]) ** 2)))
        assert raw < 0.2, (origin, raw)
        angles.append(r.angle_deg[late])
    # (during start-up a branch switch a sample earlier or later is rounding: compare after it)
    assert float(np.max(np.abs(angles[1] - angles[0]))) < 0.1
