"""Metropolis-Hastings moves against the magnetometer-heading statistics (pipeline.axis.moves)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline import PipelineParams, process
from pipeline.axis import AxisParams
from pipeline.axis.moves import accumulate, axis_cost, metropolis_correct, new_statistics
from pipeline.simulate import SimParams, simulate


def test_axis_cost_is_the_summed_thesis_residual() -> None:
    """jᵀ(tr S − S)j equals Σ c‖d × j‖² with d1 = g1 − R1ᵀR2 g2, d2 = g2 − R2ᵀR1 g1 (no forgetting)."""
    rng = np.random.default_rng(3)
    stat = new_statistics()
    j1, j2 = Rotation.random(2, random_state=4).apply([1.0, 0.0, 0.0])
    direct = np.zeros(2)
    for _ in range(50):
        r1, r2 = Rotation.random(2, random_state=int(rng.integers(1 << 30))).as_matrix()
        g1, g2 = rng.normal(size=3), rng.normal(size=3)
        c = float(rng.uniform(0.5, 2.0))
        accumulate(stat, r1, r2, g1, g2, c, 0.0)
        d1 = g1 - r1.T @ r2 @ g2
        d2 = g2 - r2.T @ r1 @ g1
        direct += c * np.array([np.sum(np.cross(d1, j1) ** 2), np.sum(np.cross(d2, j2) ** 2)])
    assert math.isclose(axis_cost(stat, 0, *j1), direct[0], rel_tol=1e-10)
    assert math.isclose(axis_cost(stat, 1, *j2), direct[1], rel_tol=1e-10)


def test_statistics_are_zero_at_the_true_hinge_axes() -> None:
    """A perfect hinge: the relative rate is parallel to the axis, so the true axes cost nothing."""
    rng = np.random.default_rng(5)
    j1 = np.array([0.0, 0.6, 0.8])
    mount = Rotation.random(random_state=6)  # sensor 2 relative to sensor 1 at zero flexion
    j2 = mount.inv().apply(j1)
    stat = new_statistics()
    for _ in range(40):
        r1 = Rotation.random(random_state=int(rng.integers(1 << 30)))
        flex = Rotation.from_rotvec(rng.uniform(-2.0, 0.0) * j1)
        r2 = r1 * flex * mount
        g1 = rng.normal(size=3)
        g2 = (flex * mount).inv().apply(g1) + rng.normal() * j2  # same body rate plus a hinge rate
        accumulate(stat, r1.as_matrix(), r2.as_matrix(), g1, g2, 1.0, 0.01)
    assert axis_cost(stat, 0, *j1) < 1e-9 * axis_cost(stat, 0, 1.0, 0.0, 0.0)
    assert axis_cost(stat, 1, *j2) < 1e-9 * axis_cost(stat, 1, 1.0, 0.0, 0.0)


def test_metropolis_rule() -> None:
    """Downhill moves are always kept; an uphill move by Δ survives with probability e^-Δ."""
    stat = np.zeros((2, 3, 3))
    stat[0] = np.diag([0.0, 0.0, 1.0])  # cost of j1 = 1 − z² … i.e. x² + y²: the minimum is ±z
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([1.0, 0.0, 0.0])  # one unit of cost more than a
    n = 20000
    o1 = np.tile(a, (n, 1))
    o2 = np.tile(a, (n, 1))
    p1 = np.tile(b, (n, 1))
    p2 = o2.copy()
    rng = np.random.default_rng(7)
    accepted = metropolis_correct(stat, p1, p2, o1, o2, rng)
    assert abs(accepted / n - math.exp(-1.0)) < 4 * math.sqrt(math.exp(-1) / n)
    assert np.all((p1 == a).all(1) | (p1 == b).all(1))  # rejected ones went back to the parent
    down = metropolis_correct(stat, np.tile(a, (10, 1)), p2[:10], np.tile(b, (10, 1)), o2[:10], rng)
    assert down == 10


def test_moves_keep_the_axis_under_soft_tissue() -> None:
    """Squats with soft-tissue wobble, 9D: without the moves the cloud wanders 9-38° off the hinge
    (a tight estimate of the last second or so); with them it stays within a few degrees."""
    with_moves, without = [], []
    for seed in range(3):
        sim = simulate(SimParams(exercise="squats", soft_tissue=True), np.random.default_rng(seed))
        truth = sim.truth
        late = truth.t >= 15.0
        for moves, out in ((True, with_moves), (False, without)):
            params = PipelineParams(axis=AxisParams(mh_moves=moves))
            r = process(sim.recording, params, seed=seed)
            e1 = np.degrees(np.arccos(np.clip(np.abs(np.sum(r.j1 * truth.j1, 1)), 0, 1)))
            e2 = np.degrees(np.arccos(np.clip(np.abs(np.sum(r.j2 * truth.j2, 1)), 0, 1)))
            out.append(float(np.median(np.maximum(e1, e2)[late])))
    assert max(with_moves) < 6.0, with_moves
    assert np.mean(with_moves) < 0.5 * np.mean(without), (with_moves, without)


def test_summary_reports_the_filter_diagnostics() -> None:
    """Resamplings and moves are counted; the MH acceptance exists only with magnetometers."""
    for magnetometer in (True, False):
        sim = simulate(
            SimParams(exercise="walking", duration_s=15.0, magnetometer=magnetometer),
            np.random.default_rng(0),
        )
        s = process(sim.recording, seed=0).summary
        assert s.resamples > 0 and s.refinement_moves >= s.escape_moves >= 0
        if magnetometer:
            assert 0.0 < s.mh_acceptance < 1.0
        else:
            assert math.isnan(s.mh_acceptance)
        assert any(line.startswith("particle filter") for line in s.lines())
