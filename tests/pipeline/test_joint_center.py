"""The accelerometer branch evidence: both sensors agree on the knee's acceleration only for the true
relative heading (pipeline.joint_center), checked on simulator truth without the filters."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import quaternion as quat
from pipeline.joint_center import N_JCOL, joint_row, score_joint_branches
from pipeline.simulate import SimParams, simulate


def _rows(exercise: str, seed: int = 0) -> np.ndarray:
    sim = simulate(SimParams(exercise=exercise, magnetometer=False), np.random.default_rng(seed))
    rec, truth = sim.recording, sim.truth
    r1 = quat.to_matrix(truth.q1)
    r2 = quat.to_matrix(truth.q2)
    dt = np.diff(rec.t)[:, None]
    gd1 = np.vstack((np.zeros((1, 3)), np.diff(rec.gyr1, axis=0) / dt))
    gd2 = np.vstack((np.zeros((1, 3)), np.diff(rec.gyr2, axis=0) / dt))
    idx = np.flatnonzero(truth.moving)[::2][:512]
    rows = np.empty((idx.shape[0], N_JCOL))
    for n, k in enumerate(idx):
        joint_row(r1[k], r2[k], rec.acc1[k], rec.acc2[k], rec.gyr1[k], rec.gyr2[k], gd1[k], gd2[k], rows[n])
    return rows


# measured right/wrong ratios (seed 0): squats 0.24, walking 0.08, seated extensions 0.6 (the knee
# barely accelerates horizontally there; the pipeline needs < 0.5 and falls back on plausibility)
@pytest.mark.parametrize(("exercise", "ratio"), [("squats", 0.4), ("walking", 0.2), ("knee_extension", 0.9)])
def test_true_heading_fits_the_knee_acceleration_and_the_flipped_one_does_not(
    exercise: str, ratio: float
) -> None:
    rows = _rows(exercise)
    out = np.empty(2)
    # the truth's earth frames share their heading: δ = 0 is the right branch, δ = π the wrong one
    score_joint_branches(rows, rows.shape[0], 0.0, out)
    right, wrong = out
    assert right < ratio * wrong


def test_scores_swap_with_the_branch() -> None:
    rows = _rows("squats")
    a = np.empty(2)
    b = np.empty(2)
    score_joint_branches(rows, rows.shape[0], 0.0, a)
    score_joint_branches(rows, rows.shape[0], np.pi, b)
    np.testing.assert_allclose(a, b[::-1], rtol=1e-6, atol=1e-9)
