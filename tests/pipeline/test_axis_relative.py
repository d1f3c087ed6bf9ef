"""The hinge in the relative orientation (pipeline.axis.relative): statistics, profile, fit, moves."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.axis.moves import metropolis_correct, new_statistics
from pipeline.axis.relative import (
    accumulate_relative,
    fit_relative,
    new_relative,
    orientation_loglik,
    profile_headings,
    relative_cost,
)

Y = np.array([0.0, 1.0, 0.0])


def _rz(psi: float) -> np.ndarray:
    return Rotation.from_rotvec([0.0, 0.0, psi]).as_matrix()


def _hinge(
    thigh: Rotation, flex_rad: np.ndarray, psi0: float, seed: int, noise_deg: float = 0.0
) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
    """Orientation pairs (R1, R2) of a hinge about the segments' y axis, sensors mounted at random.

    Sensor 2's filter has its own north, turned by −psi0 (so Rz(psi0) R2 is in sensor 1's frame);
    noise_deg of random rotation is added to each orientation. Returns the pairs and the true j1, j2.
    """
    m1, m2 = Rotation.random(2, random_state=seed)
    noise = np.random.default_rng(seed)
    pairs = []
    for k in range(len(thigh)):
        seg1 = thigh[k]
        seg2 = seg1 * Rotation.from_rotvec(flex_rad[k] * Y)
        e1, e2 = Rotation.from_rotvec(noise.normal(0.0, math.radians(noise_deg) + 1e-300, (2, 3)))
        r1 = (e1 * seg1 * m1).as_matrix()
        r2 = _rz(-psi0) @ (e2 * seg2 * m2).as_matrix()
        pairs.append((r1, r2))
    return pairs, m1.inv().apply(Y), m2.inv().apply(Y)


def _line_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)) / np.linalg.norm(a) / np.linalg.norm(b))))


def _stats(pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    rel = new_relative()
    for r1, r2 in pairs:
        accumulate_relative(rel, r1, r2, 0.01, 0.0)
    return rel


def _rich() -> tuple[Rotation, np.ndarray]:
    """A thigh swinging about a tilted axis and a knee flexing 0-70°, 400 samples."""
    t = np.linspace(0.0, 4.0, 400)
    thigh = Rotation.from_rotvec(np.outer(0.6 * np.sin(2.1 * t), [0.3, 0.9, 0.3]))
    return thigh, math.radians(35.0) * (1.0 - np.cos(2.0 * t))


def test_fit_recovers_the_axis_and_heading_offset() -> None:
    """Noise-free hinge, sensor 2's north 70° off: the fit finds both axes; the true pair fits exactly."""
    thigh, flex = _rich()
    pairs, j1, j2 = _hinge(thigh, flex, math.radians(70.0), seed=1)
    rel = _stats(pairs)
    f1, f2, info = np.zeros(3), np.zeros(3), np.zeros(3)
    variety = fit_relative(rel, f1, f2, info)
    assert variety > 0.05
    assert abs(math.degrees(info[0]) - 70.0) < 0.5
    assert info[1] == 1.0  # ψ̂ + π is no rigid-body mode here: the branch is left to the angle stage
    assert abs(info[2]) < 1e-9  # the misfit of a noise-free hinge
    assert _line_error_deg(f1, j1) < 0.1
    assert _line_error_deg(f2, j2) < 0.1
    assert abs(relative_cost(rel, j1, j2)) < 1e-9
    wrong = Rotation.from_rotvec([0.0, 0.0, math.radians(10.0)]).apply(j2)
    assert relative_cost(rel, j1, wrong) > 1e-4
    hd = np.zeros((2, 1))
    profile_headings(rel, j1[None], j2[None], hd)
    assert abs(math.degrees(math.atan2(hd[1, 0], hd[0, 0])) - 70.0) < 1e-6


def test_profiled_heading_is_sign_free() -> None:
    """Flipping j1 changes neither the misfit nor the per-sample likelihood."""
    thigh, flex = _rich()
    pairs, j1, j2 = _hinge(thigh, flex, -2.0, seed=2, noise_deg=1.0)
    rel = _stats(pairs)
    p1 = np.stack([j1, -j1, j1])
    p2 = np.stack([j2, j2, -j2])
    costs = [relative_cost(rel, a, b) for a, b in zip(p1, p2, strict=True)]
    assert max(costs) - min(costs) < 1e-12
    hd = np.zeros((2, 3))
    profile_headings(rel, p1, p2, hd)
    out = np.zeros(3)
    orientation_loglik(p1.T.copy(), p2.T.copy(), pairs[-1][0], pairs[-1][1], hd, 1.0, out)
    assert np.ptp(out) < 1e-12
    assert np.all(out <= 0.0)


def test_fit_is_not_fooled_by_a_squat() -> None:
    """Thigh and shank turn against each other by equal amounts about one axis (a squat). With the
    heading offset off by π the two look like one rigid body and every pair fits it as well as the
    hinge fits the noise (2°): the largest singular value alone picks that mode (54° off here). The
    fit, which weighs the misfit against the rotation explained, must still find the hinge."""
    t = np.linspace(0.0, 6.0, 600)
    down = 0.5 * (1.0 - np.cos(2.0 * t))  # 0..1
    thigh = Rotation.from_rotvec(np.outer(-0.8 * down, Y))  # thigh pitches back by up to 46°
    flex = 1.6 * down  # shank forward by as much: knee up to 92°
    pairs, j1, j2 = _hinge(thigh, flex, 1.0, seed=3, noise_deg=2.0)
    rel = _stats(pairs)
    f1, f2, info = np.zeros(3), np.zeros(3), np.zeros(3)
    fit_relative(rel, f1, f2, info)
    assert abs(math.degrees(info[0]) - math.degrees(1.0)) < 3.0 and info[1] > 4.0  # the branch too
    assert _line_error_deg(f1, j1) < 3.0
    assert _line_error_deg(f2, j2) < 3.0


def test_early_fit_keeps_the_best_heading_over_a_point_on_its_slope() -> None:
    """Half a second of motion: a thigh swinging 35° about a tilted axis, the knee flexing to 28°.
    Every heading offset fits within the misfit floor and the misfit has one valley, at the true
    offset. A point 120° up its slope turns the knee three times as much; it is no second minimum,
    and the fit must not take it (it did: 20-27° off the axis, as on the real hinge's first 0.3 s)."""
    t = np.linspace(0.0, 0.5, 25)
    tilt = np.array([-0.527, 0.249, -0.813])
    thigh = Rotation.from_rotvec(np.outer(0.6 * np.sin(2.1 * t + 2.57), tilt / np.linalg.norm(tilt)))
    flex = math.radians(28.0) * (1.0 - np.cos(3.8 * t)) / 2.0
    for seed in range(4):  # mountings and noise (0.1°); the slope point was 20-27° off in each
        pairs, j1, j2 = _hinge(thigh, flex, math.radians(30.0), seed=seed, noise_deg=0.1)
        f1, f2, info = np.zeros(3), np.zeros(3), np.zeros(3)
        fit_relative(_stats(pairs), f1, f2, info)
        assert abs(math.degrees(info[0]) - 30.0) < 15.0
        assert _line_error_deg(f1, j1) < 10.0
        assert _line_error_deg(f2, j2) < 10.0


def test_metropolis_uses_the_relative_misfit() -> None:
    """A move off the hinge is undone when the relative misfit counts, and kept when it does not."""
    thigh, flex = _rich()
    pairs, j1, j2 = _hinge(thigh, flex, 0.4, seed=4)
    rel = _stats(pairs)
    off = Rotation.from_rotvec([math.radians(15.0), 0.0, 0.0]).apply(j2)
    n = 50
    o1, o2 = np.tile(j1, (n, 1)), np.tile(j2, (n, 1))
    p1, p2 = o1.copy(), np.tile(off, (n, 1))
    rng = np.random.default_rng(0)
    stat = new_statistics()
    assert metropolis_correct(stat, p1, p2, o1, o2, rng, False, rel, 1e6) == 0
    assert np.allclose(p2, o2)
    p2 = np.tile(off, (n, 1))
    assert metropolis_correct(stat, p1, p2, o1, o2, rng, False, rel, 0.0) == n
