"""Property tests of pipeline.quaternion, cross-checked against scipy's Rotation (xyzw order!)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from pipeline import quaternion as Q  # noqa: N812

finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, (3,), elements=st.floats(-100.0, 100.0, allow_nan=False))


@st.composite
def unit_quats(draw: st.DrawFn) -> np.ndarray:
    q = draw(arrays(np.float64, (4,), elements=finite))
    n = float(np.linalg.norm(q))
    if n < 1e-3:
        q = np.array([1.0, 0.0, 0.0, 0.0])
        n = 1.0
    return q / n


def to_scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def from_scipy(r: Rotation) -> np.ndarray:
    return np.asarray(r.as_quat())[..., [3, 0, 1, 2]]


def same_rotation(p: np.ndarray, q: np.ndarray, atol: float = 1e-9) -> bool:
    return bool(np.allclose(p, q, atol=atol) or np.allclose(p, -q, atol=atol))


@given(unit_quats(), unit_quats(), unit_quats())
def test_multiply_is_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    left = Q.multiply(Q.multiply(a, b), c)
    right = Q.multiply(a, Q.multiply(b, c))
    np.testing.assert_allclose(left, right, atol=1e-12)


@given(unit_quats())
def test_q_times_conjugate_is_identity(q: np.ndarray) -> None:
    np.testing.assert_allclose(Q.multiply(q, Q.conjugate(q)), [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(Q.multiply(Q.conjugate(q), q), [1.0, 0.0, 0.0, 0.0], atol=1e-12)


@given(unit_quats(), vec3)
def test_rotate_preserves_norm_and_equals_matrix(q: np.ndarray, v: np.ndarray) -> None:
    w = Q.rotate(q, v)
    assert np.isclose(np.linalg.norm(w), np.linalg.norm(v), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(w, Q.to_matrix(q) @ v, atol=1e-9)
    # the sandwich product q ⊗ (0, v) ⊗ q* gives the same vector
    sandwich = Q.multiply(Q.multiply(q, np.concatenate(([0.0], v))), Q.conjugate(q))
    np.testing.assert_allclose(sandwich[1:], w, atol=1e-9)


@given(unit_quats(), vec3)
def test_rotate_matches_scipy(q: np.ndarray, v: np.ndarray) -> None:
    np.testing.assert_allclose(Q.rotate(q, v), to_scipy(q).apply(v), atol=1e-9)
    np.testing.assert_allclose(Q.to_matrix(q), to_scipy(q).as_matrix(), atol=1e-12)


@given(unit_quats(), unit_quats())
def test_multiply_matches_scipy_composition(a: np.ndarray, b: np.ndarray) -> None:
    assert same_rotation(Q.multiply(a, b), from_scipy(to_scipy(a) * to_scipy(b)))


@given(unit_quats())
def test_matrix_round_trip(q: np.ndarray) -> None:
    assert same_rotation(Q.from_matrix(Q.to_matrix(q)), q)
    assert Q.from_matrix(Q.to_matrix(q))[0] >= 0.0


@given(unit_quats())
def test_rotvec_round_trip_and_scipy(q: np.ndarray) -> None:
    rv = Q.to_rotvec(q)
    assert np.linalg.norm(rv) <= np.pi + 1e-12
    assert same_rotation(Q.from_rotvec(rv), q)
    # scipy's rotvec is in [0, π] as well; at exactly π both ±axis are valid
    if np.linalg.norm(rv) < np.pi - 1e-6:
        np.testing.assert_allclose(rv, to_scipy(q).as_rotvec(), atol=1e-9)


@given(arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0, allow_nan=False)))
def test_from_rotvec_matches_scipy(rv: np.ndarray) -> None:
    assert same_rotation(Q.from_rotvec(rv), from_scipy(Rotation.from_rotvec(rv)))


def test_small_rotvec_series() -> None:
    rv = np.array([1e-10, -2e-10, 3e-11])
    np.testing.assert_allclose(Q.to_rotvec(Q.from_rotvec(rv)), rv, rtol=1e-6, atol=1e-20)


@given(vec3.filter(lambda a: np.linalg.norm(a) > 1e-3), st.floats(-6.0, 6.0))
def test_axis_angle_matches_rotvec(axis: np.ndarray, angle: float) -> None:
    u = axis / np.linalg.norm(axis)
    assert same_rotation(Q.from_axis_angle(axis, angle), Q.from_rotvec(u * angle))


@given(unit_quats(), unit_quats())
def test_slerp_endpoints_and_midpoint(a: np.ndarray, b: np.ndarray) -> None:
    assert same_rotation(Q.slerp(a, b, 0.0), a, atol=1e-9)
    assert same_rotation(Q.slerp(a, b, 1.0), b, atol=1e-9)
    mid = Q.slerp(a, b, 0.5)
    total = float(Q.angle_between(a, b))
    assert np.isclose(float(Q.angle_between(a, mid)), total / 2, atol=1e-7)
    assert np.isclose(float(Q.angle_between(mid, b)), total / 2, atol=1e-7)


@given(unit_quats(), unit_quats())
def test_angle_between_matches_scipy(a: np.ndarray, b: np.ndarray) -> None:
    expected = (to_scipy(a).inv() * to_scipy(b)).magnitude()
    assert np.isclose(float(Q.angle_between(a, b)), expected, atol=1e-7)
    assert np.isclose(float(Q.angle_between(a, b, degrees=True)), np.degrees(expected), atol=1e-5)


@given(unit_quats())
def test_heading_removal(q: np.ndarray) -> None:
    psi = float(Q.heading(q))
    assert -np.pi < psi <= np.pi
    q_incl = Q.multiply(Q.rotz(-psi), q)
    # what remains has no rotation about earth z (swing-twist decomposition)
    assert abs(q_incl[3]) < 1e-9


@given(st.floats(-3.1, 3.1), unit_quats())
def test_rotz_adds_heading(angle: float, q: np.ndarray) -> None:
    assume(q[0] ** 2 + q[3] ** 2 > 1e-6)  # heading is undefined for pure 180° tilts
    tilt = Q.multiply(Q.rotz(-Q.heading(q)), q)
    psi = float(Q.heading(Q.multiply(Q.rotz(angle), tilt)))
    assert np.isclose(np.angle(np.exp(1j * (psi - angle))), 0.0, atol=1e-7)
    np.testing.assert_allclose(
        Q.rotate(Q.rotz(angle), [1.0, 0.0, 0.0]), [np.cos(angle), np.sin(angle), 0.0], atol=1e-12
    )


def test_heading_of_yaw_only_equals_euler_yaw() -> None:
    r = Rotation.from_euler("z", 0.7)
    assert np.isclose(float(Q.heading(from_scipy(r))), 0.7)


@settings(max_examples=20)
@given(st.integers(1, 5))
def test_vectorised_shapes_broadcast(n: int) -> None:
    rng = np.random.default_rng(n)
    q = Q.normalize(rng.normal(size=(n, 1, 4)))
    v = rng.normal(size=(1, 3, 3))
    assert Q.rotate(q, v).shape == (n, 3, 3)
    assert Q.multiply(q, Q.identity((1, 2))).shape == (n, 2, 4)
    assert Q.to_matrix(q).shape == (n, 1, 3, 3)
    assert Q.heading(q).shape == (n, 1)
    assert Q.slerp(q, Q.identity(), np.linspace(0, 1, 2)).shape == (n, 2, 4)


def test_non_unit_input_raises() -> None:
    bad = np.array([1.0, 0.1, 0.0, 0.0])
    for fn in (lambda: Q.rotate(bad, [1.0, 0.0, 0.0]), lambda: Q.to_matrix(bad), lambda: Q.to_rotvec(bad),
               lambda: Q.heading(bad), lambda: Q.angle_between(bad, Q.identity()),
               lambda: Q.slerp(bad, Q.identity(), 0.5)):  # fmt: skip
        with pytest.raises(Q.NonUnitQuaternionError, match="norm"):
            fn()
    with pytest.raises(ValueError, match="normalised"):
        Q.normalize(np.zeros(4))


def test_bad_shapes_raise() -> None:
    with pytest.raises(Q.QuaternionShapeError, match=r"\(\.\.\., 4\)"):
        Q.multiply(np.zeros(3), Q.identity())
    with pytest.raises(Q.QuaternionShapeError, match=r"\(\.\.\., 3\)"):
        Q.rotate(Q.identity(), np.zeros(4))
    with pytest.raises(Q.QuaternionShapeError, match="3, 3"):
        Q.from_matrix(np.eye(4))
