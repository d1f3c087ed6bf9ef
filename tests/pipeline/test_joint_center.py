"""The accelerometer branch evidence: both sensors agree on the knee's acceleration only for the true
relative heading (pipeline.joint_center), checked on simulator truth without the filters."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import quaternion as quat
from pipeline.angle_state import AngleParams
from pipeline.joint_center import N_JCOL, bounded_solve, joint_row, score_joint_branches
from pipeline.simulate import SimParams, simulate

LEVER = AngleParams().joint_max_lever_m


def _lowpass(x: np.ndarray, t: np.ndarray, tau: float) -> np.ndarray:
    """Two first-order stages along axis 0, as pipeline.heading filters the joint rows online."""
    out = np.empty_like(x)
    s1 = x[0].copy()
    s2 = x[0].copy()
    for k in range(x.shape[0]):
        a = min(1.0, (t[k] - t[k - 1]) / tau) if k else 1.0
        s1 += a * (x[k] - s1)
        s2 += a * (s1 - s2)
        out[k] = s2
    return out


def _rows(exercise: str, seed: int = 0, lowpass_tau: float = 0.0, **kw: object) -> np.ndarray:
    sim = simulate(SimParams(exercise=exercise, magnetometer=False, **kw), np.random.default_rng(seed))
    rec, truth = sim.recording, sim.truth
    r1 = quat.to_matrix(truth.q1)
    r2 = quat.to_matrix(truth.q2)
    dt = np.diff(rec.t)[:, None]
    gd1 = np.vstack((np.zeros((1, 3)), np.diff(rec.gyr1, axis=0) / dt))
    gd2 = np.vstack((np.zeros((1, 3)), np.diff(rec.gyr2, axis=0) / dt))
    rows = np.empty((len(rec), N_JCOL))
    for k in range(len(rec)):
        joint_row(r1[k], r2[k], rec.acc1[k], rec.acc2[k], rec.gyr1[k], rec.gyr2[k], gd1[k], gd2[k], rows[k])
    if lowpass_tau > 0.0:
        rows = _lowpass(rows, rec.t, lowpass_tau)
    return rows[np.flatnonzero(truth.moving)[::2][:512]]


# measured right/wrong ratios (seed 0): squats 0.24, walking 0.08, seated extensions 0.6 (the knee
# barely accelerates horizontally there; the pipeline needs < 0.5 and falls back on plausibility)
@pytest.mark.parametrize(("exercise", "ratio"), [("squats", 0.4), ("walking", 0.2), ("knee_extension", 0.9)])
def test_true_heading_fits_the_knee_acceleration_and_the_flipped_one_does_not(
    exercise: str, ratio: float
) -> None:
    rows = _rows(exercise)
    out = np.empty(3)
    # the truth's earth frames share their heading: δ = 0 is the right branch, δ = π the wrong one
    score_joint_branches(rows, rows.shape[0], 0.0, LEVER, out)
    right, wrong, t_stat = out
    assert right < ratio * wrong
    assert t_stat > 0.0


def test_scores_swap_with_the_branch() -> None:
    rows = _rows("squats")
    a = np.empty(3)
    b = np.empty(3)
    score_joint_branches(rows, rows.shape[0], 0.0, LEVER, a)
    score_joint_branches(rows, rows.shape[0], np.pi, LEVER, b)
    np.testing.assert_allclose(a[:2], b[1::-1], rtol=1e-6, atol=1e-9)
    assert a[2] == pytest.approx(-b[2], rel=1e-6)


def test_lowpass_separates_the_branches_under_soft_tissue() -> None:
    """Squats with soft tissue: unfiltered, both branches carry the same large residual (right/wrong
    0.91-1.02 over seeds 0-5, measured). Low-passed alike, as the pipeline does, the right branch is
    clearly lower (measured 0.55-0.75) and the per-block difference favours it (t 1.9-6.1 on this
    first window; the pipeline decides on t > joint_t_min over later windows too)."""
    params = AngleParams()
    for seed in range(6):
        kw = dict(soft_tissue=True, off_axis_deg=4.0)
        raw = _rows("squats", seed, 0.0, **kw)
        low = _rows("squats", seed, params.joint_lowpass_tau_s, **kw)
        a = np.empty(3)
        b = np.empty(3)
        score_joint_branches(raw, raw.shape[0], 0.0, LEVER, a)
        score_joint_branches(low, low.shape[0], 0.0, LEVER, b)
        assert b[0] < params.joint_weak_ratio * b[1], seed
        assert b[0] / b[1] < a[0] / a[1] - 0.1, seed
        assert b[2] > 1.5, seed


def test_lowpass_keeps_the_equation() -> None:
    """Filtering every column alike keeps the ideal joint-centre fit exact: the right branch's residual
    is still far below the wrong one's."""
    rows = _rows("squats", lowpass_tau=AngleParams().joint_lowpass_tau_s)
    out = np.empty(3)
    score_joint_branches(rows, rows.shape[0], 0.0, LEVER, out)
    assert out[0] < 0.4 * out[1]


def test_bounded_solve_is_the_ridge_inside_the_ball_and_the_constrained_minimum_on_it() -> None:
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(40, 6))
    d = jac @ rng.normal(size=6) * 2.0 + 0.1 * rng.normal(size=40)
    jtj, jtd = jac.T @ jac, jac.T @ d
    lam = 1e-3
    ridge = np.linalg.solve(jtj + lam * np.eye(6), jtd)
    o = np.empty(6)
    bounded_solve(jtj, jtd, lam, 10.0 * np.linalg.norm(ridge), o)
    np.testing.assert_allclose(o, ridge, rtol=1e-9, atol=1e-12)

    radius = 0.3 * np.linalg.norm(ridge)
    bounded_solve(jtj, jtd, lam, radius, o)
    assert np.linalg.norm(o) == pytest.approx(radius, rel=1e-6)
    # KKT: the objective's gradient points straight into the ball (−μ·o with μ > 0)
    grad = jtj @ o - jtd + lam * o
    assert np.dot(grad, o) < 0.0
    along = grad @ o / (o @ o) * o
    np.testing.assert_allclose(grad, along, atol=1e-6 * np.linalg.norm(grad))

    # and no point on the sphere does better
    def cost(x: np.ndarray) -> float:
        return float(np.sum((jac @ x - d) ** 2) + lam * x @ x)

    others = rng.normal(size=(2000, 6))
    others *= radius / np.linalg.norm(others, axis=1, keepdims=True)
    assert cost(o) <= min(cost(x) for x in others)


def test_lever_bound_widens_the_gap_in_squats() -> None:
    """In squats the wrong branch explains the knee's acceleration only with lever arms of 1-2 m (the
    truth is 0.2 m per sensor, measured): bounded to a leg's size its residual grows, the right
    branch's does not."""
    rows = _rows("squats", lowpass_tau=AngleParams().joint_lowpass_tau_s)
    free = np.empty(3)
    bounded = np.empty(3)
    score_joint_branches(rows, rows.shape[0], 0.0, 1e9, free)
    score_joint_branches(rows, rows.shape[0], 0.0, LEVER, bounded)
    assert bounded[0] == pytest.approx(free[0], rel=1e-6)
    assert bounded[1] > 1.5 * free[1]
