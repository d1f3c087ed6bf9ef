"""Metropolis-Hastings moves against the magnetometer-heading statistics (pipeline.axis.moves)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline import PipelineParams, process
from pipeline import quaternion as quat
from pipeline.axis import AxisParams
from pipeline.axis.moves import (
    M_ROWS,
    accumulate,
    axis_cost,
    fit_heading,
    heading_observability,
    largest_eigenvalue,
    metropolis_correct,
    new_statistics,
    refresh,
)
from pipeline.axis.relative import new_relative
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
    refresh(stat, 0.0)
    assert math.isclose(axis_cost(stat, 0, *j1), direct[0], rel_tol=1e-10)
    assert math.isclose(axis_cost(stat, 1, *j2), direct[1], rel_tol=1e-10)


def _hinge_sample(
    rng: np.random.Generator,
    j1: np.ndarray,
    mount: Rotation,
    r1: Rotation | None = None,
    g1: np.ndarray | None = None,
) -> tuple[Rotation, Rotation, np.ndarray, np.ndarray]:
    """One sample of a perfect hinge about j1 (sensor-1 frame): sensor 1 at r1 (random if None) turning
    at g1 (random if None), sensor 2 = r1 · flexion · mount, with the same body rate plus a hinge rate.
    Returns r1, r2 (q_earth_sensor) and g1, g2 (rad/s, sensor frames)."""
    if r1 is None:
        r1 = Rotation.random(random_state=int(rng.integers(1 << 30)))
    flex = Rotation.from_rotvec(rng.uniform(-2.0, 0.0) * j1)
    r2 = r1 * flex * mount
    if g1 is None:
        g1 = rng.normal(size=3)
    g2 = (flex * mount).inv().apply(g1) + rng.normal() * mount.inv().apply(j1)
    return r1, r2, g1, g2


def test_statistics_are_zero_at_the_true_hinge_axes() -> None:
    """A perfect hinge: the relative rate is parallel to the axis, so the true axes cost nothing."""
    rng = np.random.default_rng(5)
    j1 = np.array([0.0, 0.6, 0.8])
    mount = Rotation.random(random_state=6)  # sensor 2 relative to sensor 1 at zero flexion
    j2 = mount.inv().apply(j1)
    stat = new_statistics()
    for _ in range(40):
        r1, r2, g1, g2 = _hinge_sample(rng, j1, mount)
        accumulate(stat, r1.as_matrix(), r2.as_matrix(), g1, g2, 1.0, 0.01)
    refresh(stat, 0.0)
    assert axis_cost(stat, 0, *j1) < 1e-9 * axis_cost(stat, 0, 1.0, 0.0, 0.0)
    assert axis_cost(stat, 1, *j2) < 1e-9 * axis_cost(stat, 1, 1.0, 0.0, 0.0)


def test_heading_offset_is_fitted_from_the_hinge() -> None:
    """Sensor 2's heading off by ψ₀ (a local field turned its north): the fit finds ψ₀, and the
    statistics at ψ₀ cost nothing at the true axes, as with a right heading."""
    rng = np.random.default_rng(8)
    j1 = np.array([0.3, 0.9, 0.3]) / np.linalg.norm([0.3, 0.9, 0.3])
    mount = Rotation.random(random_state=9)
    psi0 = math.radians(27.0)
    stat = new_statistics()
    for _ in range(200):
        r1, r2, g1, g2 = _hinge_sample(rng, j1, mount)
        r2_seen = Rotation.from_euler("z", -psi0) * r2  # its filter's north is turned by −ψ₀
        accumulate(stat, r1.as_matrix(), r2_seen.as_matrix(), g1, g2, 1.0, 0.0)
    psi = fit_heading(stat, 1.0)
    assert abs(math.degrees(psi - psi0)) < 0.5
    refresh(stat, psi0)
    assert axis_cost(stat, 0, *j1) < 1e-9 * axis_cost(stat, 0, 1.0, 0.0, 0.0)
    refresh(stat, 0.0)
    assert axis_cost(stat, 0, *j1) > 1e-3 * axis_cost(stat, 0, 1.0, 0.0, 0.0)


def test_metropolis_rule() -> None:
    """Downhill moves are always kept; an uphill move by Δ survives with probability e^-Δ."""
    stat = new_statistics()
    stat[0, M_ROWS:, :3] = np.diag([0.0, 0.0, 1.0])  # cost of j1 = 1 − z², i.e. x² + y²: minimum ±z
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([1.0, 0.0, 0.0])  # one unit of cost more than a
    n = 20000
    o1 = np.tile(a, (n, 1))
    o2 = np.tile(a, (n, 1))
    p1 = np.tile(b, (n, 1))
    p2 = o2.copy()
    rng = np.random.default_rng(7)
    rel = new_relative()
    accepted = metropolis_correct(stat, p1, p2, o1, o2, rng, True, rel, 0.0)
    assert abs(accepted / n - math.exp(-1.0)) < 4 * math.sqrt(math.exp(-1) / n)
    assert np.all((p1 == a).all(1) | (p1 == b).all(1))  # rejected ones went back to the parent
    down = metropolis_correct(
        stat, np.tile(a, (10, 1)), p2[:10], np.tile(b, (10, 1)), o2[:10], rng, True, rel, 0.0
    )
    assert down == 10


def _worse_axis_error_deg(r, truth, late):  # type: ignore[no-untyped-def]
    e1 = np.degrees(np.arccos(np.clip(np.abs(np.sum(r.j1 * truth.j1, 1)), 0, 1)))
    e2 = np.degrees(np.arccos(np.clip(np.abs(np.sum(r.j2 * truth.j2, 1)), 0, 1)))
    return float(np.median(np.maximum(e1, e2)[late]))


def test_moves_keep_the_axis_under_soft_tissue() -> None:
    """Walking with soft-tissue wobble, 9D: without the moves the cloud tracks the last second or so
    and sits 2-4° off the hinge (measured 4.3 / 2.0 / 3.0°); with them 0.4-1.0°."""
    with_moves, without = [], []
    for seed in range(3):
        sim = simulate(SimParams(exercise="walking", soft_tissue=True), np.random.default_rng(seed))
        late = sim.truth.t >= 15.0
        for moves, out in ((True, with_moves), (False, without)):
            r = process(sim.recording, PipelineParams(axis=AxisParams(mh_moves=moves)), seed=seed)
            out.append(_worse_axis_error_deg(r, sim.truth, late))
    assert max(with_moves) < 2.0, with_moves
    assert np.mean(with_moves) < 0.5 * np.mean(without), (with_moves, without)


def _turn_magnetometer_2(rec, truth, psi_deg: float):  # type: ignore[no-untyped-def]
    """Sensor 2's magnetometer in a homogeneous local field turned by ψ about the vertical: same norm,
    same dip, a north ψ away (what no norm or dip check can see)."""
    r2 = quat.to_matrix(truth.q2)
    rz = Rotation.from_euler("z", psi_deg, degrees=True).as_matrix()
    return replace(rec, mag2=np.einsum("nji,jk,nkl,nl->ni", r2, rz, r2, rec.mag2))


def test_a_turned_magnetometer_is_not_trusted() -> None:
    """One magnetometer's north 45° off, soft tissue. Walking shows the offset to the gyros (the
    fitted heading offset is ~45°, so no moves); seated extensions cannot show it (motion in one
    plane, so no moves either). Moves built on that heading, without the checks, put the axis 7-33°
    (walking) and 14-45° (extensions) off and the extension angle 1.7-7.6° (std) off, seeds 0-3;
    with the checks both are as good as without the moves."""
    for exercise, seed in (("walking", 0), ("knee_extension", 2)):
        sim = simulate(SimParams(exercise=exercise, soft_tissue=True), np.random.default_rng(seed))
        rec = _turn_magnetometer_2(sim.recording, sim.truth, 45.0)
        late = sim.truth.t >= 10.0
        on = process(rec, seed=seed)
        off = process(rec, PipelineParams(axis=AxisParams(mh_moves=False)), seed=seed)
        e_on, e_off = _worse_axis_error_deg(on, sim.truth, late), _worse_axis_error_deg(off, sim.truth, late)
        assert e_on < e_off + 2.0, (exercise, e_on, e_off)
        s_on = float(np.std(on.angle_deg[late] - sim.truth.angle_deg[late]))
        s_off = float(np.std(off.angle_deg[late] - sim.truth.angle_deg[late]))
        assert s_on < s_off + 0.5, (exercise, s_on, s_off)


def test_heading_observability_separates_planar_from_rich_motion() -> None:
    """A still thigh and a shank swinging about the knee (seated extensions): a heading offset only
    turns the direction the relative rate keeps, and a turned axis explains it as well. With both
    segments turning about changing axes it shows at once."""
    rng = np.random.default_rng(11)
    mount = Rotation.random(random_state=12)
    j1 = np.array([1.0, 0.0, 0.0])
    thigh = Rotation.random(random_state=13)
    for planar in (True, False):
        stat = new_statistics()
        for _ in range(300):
            if planar:
                r1, r2, g1, g2 = _hinge_sample(rng, j1, mount, thigh, np.zeros(3))
            else:
                r1, r2, g1, g2 = _hinge_sample(rng, j1, mount)
            accumulate(stat, r1.as_matrix(), r2.as_matrix(), g1, g2, 1.0, 0.0)
        prior = 300.0 * 0.5**2
        obs = heading_observability(stat, fit_heading(stat, prior), prior)
        assert (obs < 0.1) if planar else (obs > 1.0), (planar, obs)


def test_summary_reports_the_filter_diagnostics() -> None:
    """Resamplings and moves are counted; the MH acceptance is a fraction (both models move)."""
    for magnetometer in (True, False):
        sim = simulate(
            SimParams(exercise="walking", duration_s=15.0, magnetometer=magnetometer),
            np.random.default_rng(0),
        )
        s = process(sim.recording, seed=0).summary
        assert s.resamples > 0 and s.refinement_moves >= s.escape_moves >= 0
        assert s.refinement_moves >= s.relative_moves >= 1
        assert 0.0 < s.mh_acceptance < 1.0
        assert any(line.startswith("particle filter") for line in s.lines())


def test_largest_eigenvalue_matches_lapack() -> None:
    rng = np.random.default_rng(14)
    for _ in range(200):
        a = rng.normal(size=(3, 3))
        s = a @ a.T * rng.uniform(0.01, 100.0)
        assert math.isclose(largest_eigenvalue(s), float(np.linalg.eigvalsh(s)[-1]), rel_tol=1e-9)
    assert largest_eigenvalue(np.diag([1.0, 3.0, 2.0])) == 3.0
