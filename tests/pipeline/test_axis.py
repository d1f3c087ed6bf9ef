"""Axis particle filter: resampling unbiasedness, the principal axis, the measurement models."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.axis import AxisParams, effective_sample_size
from pipeline.axis.model import own_heading_loglik, seel_loglik, seel_residual, thesis_loglik
from pipeline.axis.resampling import ancestors_for
from pipeline.axis.sphere import principal_axis


@pytest.mark.parametrize("scheme", ["residual_systematic", "systematic"])
def test_resampling_is_unbiased(scheme: str) -> None:
    """E[copies of i] = N·wᵢ, estimated over many draws."""
    rng = np.random.default_rng(1)
    w = rng.dirichlet(np.ones(20) * 0.5)
    counts = np.zeros(20)
    reps = 4000
    for _ in range(reps):
        counts += np.bincount(ancestors_for(scheme, w, rng), minlength=20)
    expected = 20 * w
    # each count's variance is < 1 per draw for these low-variance schemes
    assert np.allclose(counts / reps, expected, atol=4.0 / np.sqrt(reps) + 1e-3)


@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=60), st.floats(0.0, 0.999))
@settings(max_examples=200, deadline=None)
def test_rsr_copies_bounded_and_complete(raw: list[float], u: float) -> None:
    w = np.asarray(raw) + 1e-9
    w /= w.sum()
    anc = ancestors_for("residual_systematic", w, np.random.default_rng(0))
    counts = np.bincount(anc, minlength=w.size)
    assert anc.size == w.size
    # residual systematic: every particle gets floor(N w) or floor(N w) + 1 copies
    assert np.all(counts >= np.floor(w.size * w) - 1e-9)
    assert np.all(counts <= np.floor(w.size * w) + 1 + 1e-9)


def test_ancestors_rejects_bad_weights() -> None:
    with pytest.raises(ValueError, match="summing to 1"):
        ancestors_for("systematic", np.array([0.5, 0.6]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown resampling"):
        ancestors_for("multinomialx", np.array([1.0]), np.random.default_rng(0))


def test_effective_sample_size() -> None:
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10.0)
    assert effective_sample_size(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0)


def test_principal_axis_is_sign_free_and_continuous() -> None:
    rng = np.random.default_rng(3)
    axis = np.array([0.0, 0.6, 0.8])
    p = axis + 0.05 * rng.standard_normal((200, 3))
    p[::2] *= -1  # half the cloud points the other way: same axis
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    w = np.full(200, 1 / 200)
    prev = np.array([0.0, -1.0, 0.0])
    spread = principal_axis(p, w, prev, 50)
    assert np.degrees(np.arccos(abs(prev @ axis))) < 1.0
    assert prev @ axis < 0  # keeps the sign of the previous estimate
    assert 1.0 < np.degrees(spread) < 6.0


def test_seel_likelihood_is_maximal_at_the_true_axes() -> None:
    rng = np.random.default_rng(4)
    j1 = np.array([0.0, 0.0, 1.0])
    j2 = np.array([1.0, 0.0, 0.0])
    p1 = np.vstack([j1, rng.standard_normal((50, 3))])
    p2 = np.vstack([j2, rng.standard_normal((50, 3))])
    p1 /= np.linalg.norm(p1, axis=1, keepdims=True)
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    total = np.zeros(51)
    ll = np.zeros(51)
    for _ in range(100):
        # hinge: same rate perpendicular to the axis on both sides, any rate along it
        perp = rng.standard_normal(2)
        g1 = np.array([perp[0], perp[1], rng.standard_normal()])
        g2 = np.array([rng.standard_normal(), perp[0], perp[1]])
        seel_loglik(p1.T.copy(), p2.T.copy(), g1, g2, 1.0, ll)
        total += ll
        assert abs(seel_residual(g1[None], g2[None], j1, j2)[0]) < 1e-12
    assert int(np.argmax(total)) == 0


def test_axis_params_validation() -> None:
    with pytest.raises(ValueError, match="unknown axis model"):
        AxisParams(model="nope")
    with pytest.raises(ValueError, match="n_particles"):
        AxisParams(n_particles=3)


def _hinge_sample(
    rng: np.random.Generator, j1: np.ndarray, mount: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One hinge sample: orientations R1, R2 (earth ← sensor) and rates g1, g2 (sensor frames).

    Sensor 2 sits at R2 = R1 · Rot(j1, α) · mount, so its axis is j2 = mountᵀ j1 and R1 j1 = R2 j2;
    the relative rate is α̇ along that earth axis.
    """
    r1 = Rotation.random(random_state=rng).as_matrix()
    alpha = rng.uniform(-1.5, 1.5)
    r2 = r1 @ Rotation.from_rotvec(alpha * j1).as_matrix() @ mount
    g1 = rng.normal(0.0, 2.0, 3)
    g2 = r2.T @ (r1 @ g1 + rng.normal(0.0, 3.0) * (r1 @ j1))
    return r1, r2, g1, g2


def test_own_heading_thesis_term_needs_no_relative_heading() -> None:
    """No magnetometer: sensor 2's earth frame is off by an unknown heading ψ. The thesis term with
    each particle's own heading is still zero at the true axes (either sign), whatever the angle
    stage's δ, and the plain thesis term with the uncorrected orientations is not."""
    rng = np.random.default_rng(11)
    j1 = np.array([0.6, 0.0, 0.8])
    mount = Rotation.random(random_state=rng).as_matrix()
    j2 = mount.T @ j1
    p1 = np.vstack([j1, -j1, rng.standard_normal((40, 3))])
    p2 = np.vstack([j2, j2, rng.standard_normal((40, 3))])
    p1 /= np.linalg.norm(p1, axis=1, keepdims=True)
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    c1, c2 = p1.T.copy(), p2.T.copy()  # the models take the particles as columns
    wrong_delta = Rotation.from_euler("z", 1.1).as_matrix()  # the angle stage's δ, far off
    ll = np.zeros(42)
    ll_plain = np.zeros(42)
    total = np.zeros(42)
    checked = 0
    for _ in range(60):
        r1, r2, g1, g2 = _hinge_sample(rng, j1, mount)
        r2_est = Rotation.from_euler("z", 0.7).as_matrix() @ r2  # heading error ψ = 0.7 rad
        own_heading_loglik(c1, c2, r1, r2_est, g1, g2, wrong_delta, 1.0, ll)
        if np.hypot(*(r1 @ j1)[:2]) ** 2 > 0.1:  # nearer the vertical, the angle stage's δ stands in
            assert ll[0] > -1e-18 and ll[1] > -1e-18  # zero residual at the true lines, both signs
            checked += 1
        total += ll
        r12 = r1.T @ r2_est
        thesis_loglik(c1, c2, g1 - r12 @ g2, g2 - r12.T @ g1, 1.0, ll_plain)
    assert checked > 40
    assert np.all(total[2:] < -1.0)  # every random pair is far worse
    assert ll_plain[0] < -1e-3  # the plain term blames the true axes for the heading error
