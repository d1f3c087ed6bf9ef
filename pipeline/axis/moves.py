"""Metropolis-Hastings moves of the axis particles against all data so far (resample-move, IBIS).

A particle filter on a *static* parameter forgets: every resampling copies particles, roughening
jitters them, and what the cloud remembers of earlier samples lasts only as long as the
likelihood can pull jittered particles back. Under soft tissue the per-sample likelihood is
noisy and over-confident, resampling runs tens of times a second, and the cloud becomes a tight
(0.5-1°) estimate of the last second or two that wanders 10-40° from the hinge (squats with soft
tissue, 9D: the thesis model fitted offline over the recording is within 2°, the filter was not).

The cure is Chopin's iterated batch importance sampling (2002) / Gilks & Berzuini's resample-move
(2001): after resampling, each roughened particle is a Metropolis-Hastings proposal from its
parent, accepted against the posterior of *all* data so far. That posterior is cheap here: with a
known relative heading, the thesis term (eq. 3.5) is a quadratic form in each axis,

    Σₜ cₜ ‖dₙ,ₜ × jₙ‖² = jₙᵀ (tr(Sₙ) I − Sₙ) jₙ,   Sₙ = Σₜ cₜ dₙ,ₜ dₙ,ₜᵀ,

with d1 = g1 − R1ᵀR2 g2 (sensor-1 frame), d2 = g2 − R2ᵀR1 g1 (sensor-2 frame) and cₜ the
sample's likelihood scale (1/(2σ²), s²/rad², times the rate weight). S1, S2 (3 × 3 each) are
its sufficient statistics, decaying with a time constant of a minute so that a slowly changing
heading error does not stay in them for ever.

The relative heading comes from the magnetometers (both orientation filters then share one
north), so the statistics are only fed while both magnetometers are recent. They are the
proposal's yardstick, not the filter's weights: the weights keep the heading-free hybrid model.

A magnetometer can mislead without any change of field norm or dip: a homogeneous local field
(steel nearby) turns one sensor's north by tens of degrees. So the statistics also hold the
moments that give S for any heading offset ψ of sensor 2 against sensor 1 (the relative rates
are linear in 1, cos ψ, sin ψ), and every second the ψ that best explains all data is fitted
(``fit_heading``, with a prior towards 0). The moves run only while the gyros confirm the
magnetometers: the fit is near 0 *and* the data pin ψ down better than the prior
(``heading_observability``). In motion in one plane (squats, seated extensions) a wrong heading
cannot be told from a right one by the gyros, and moves built on a wrong one pulled the axis
14-45° off (extensions with one north 45° off, soft tissue), so there are none.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.axis.relative import relative_cost
from pipeline.axis.sphere import rotate

FloatArray = NDArray[np.float64]


#: rows of the statistics array: 0-8 the 9 × 9 moment matrix Mₙ, 9-11 (columns 0-2) Sₙ(ψ̂)
M_ROWS = 9
N_ROWS = 12


def new_statistics() -> FloatArray:
    """Zeroed statistics (2, N_ROWS, 9): per sensor n the moment matrix Mₙ (rows 0-8) and the
    3 × 3 Sₙ(ψ̂) at the fitted heading offset (rows 9-11, columns 0-2); units s²/rad² · rad²/s²."""
    return np.zeros((2, N_ROWS, 9))


@nb.njit(cache=True, inline="always")
def _rate_terms(
    g: FloatArray, r: FloatArray, ux: float, uy: float, uz: float, turn: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Coefficients of g − Rᵀ Rz(turn·ψ) u in (1, cos ψ, sin ψ), three each; turn = ±1.

    With Rz(ψ) u = (0, 0, uz) + cos ψ (ux, uy, 0) + sin ψ (−uy, ux, 0). A tuple, not an array: this
    runs every sample.
    """
    return (
        g[0] - r[2, 0] * uz,
        g[1] - r[2, 1] * uz,
        g[2] - r[2, 2] * uz,
        -(r[0, 0] * ux + r[1, 0] * uy),
        -(r[0, 1] * ux + r[1, 1] * uy),
        -(r[0, 2] * ux + r[1, 2] * uy),
        turn * (r[0, 0] * uy - r[1, 0] * ux),
        turn * (r[0, 1] * uy - r[1, 1] * ux),
        turn * (r[0, 2] * uy - r[1, 2] * ux),
    )


@nb.njit(cache=True)
def accumulate(
    stat: FloatArray, r1: FloatArray, r2: FloatArray, g1: FloatArray, g2: FloatArray, c: float, forget: float
) -> None:
    """Mₙ := (1 − forget)·Mₙ + c·vₙvₙᵀ for one sample (Sₙ is refreshed by ``refresh``).

    With a heading offset ψ of sensor 2 against sensor 1 (R2 → Rz(ψ) R2), the relative rates are
    linear in (1, cos ψ, sin ψ): d1(ψ) = v1[0:3] + cos ψ·v1[3:6] + sin ψ·v1[6:9] and likewise d2,
    so Sₙ(ψ) = Σ c dₙ dₙᵀ follows from Mₙ for any ψ. r1, r2 (3, 3): q_earth_sensor of each sensor;
    g1, g2 (3,) rad/s in their sensor frames; c ≥ 0 the sample's likelihood scale; forget in [0, 1].
    """
    # earth-frame rates u = R g; Rz(ψ) u2 = (0, 0, u2z) + cos ψ (u2x, u2y, 0) + sin ψ (−u2y, u2x, 0)
    u1x, u1y, u1z = rotate(r1, g1)
    u2x, u2y, u2z = rotate(r2, g2)
    # d1(ψ) = g1 − R1ᵀ Rz(ψ) u2 (sensor 1); d2(ψ) = g2 − R2ᵀ Rz(−ψ) u1 (sensor 2)
    v1 = _rate_terms(g1, r1, u2x, u2y, u2z, 1.0)
    v2 = _rate_terms(g2, r2, u1x, u1y, u1z, -1.0)
    keep = 1.0 - forget
    for a in range(9):
        for b in range(9):
            stat[0, a, b] = keep * stat[0, a, b] + c * v1[a] * v1[b]
            stat[1, a, b] = keep * stat[1, a, b] + c * v2[a] * v2[b]


@nb.njit(cache=True)
def _s_at(stat: FloatArray, n: int, cos_psi: float, sin_psi: float, out: FloatArray) -> None:
    """out (3, 3) := Sₙ(ψ) = Σ_ab f_a f_b Mₙ[block a, block b], f = (1, cos ψ, sin ψ)."""
    f0, f1, f2 = 1.0, cos_psi, sin_psi
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for a in range(3):
                fa = f0 if a == 0 else (f1 if a == 1 else f2)
                for b in range(3):
                    fb = f0 if b == 0 else (f1 if b == 1 else f2)
                    acc += fa * fb * stat[n, 3 * a + i, 3 * b + j]
            out[i, j] = acc


@nb.njit(cache=True)
def refresh(stat: FloatArray, psi: float) -> None:
    """Sₙ(ψ) into rows 9-11 of both sensors' statistics."""
    c, sn = math.cos(psi), math.sin(psi)
    for n in range(2):
        _s_at(stat, n, c, sn, stat[n, M_ROWS:, :3])  # reads rows 0-8, writes rows 9-11


@nb.njit(cache=True)
def largest_eigenvalue(s: FloatArray) -> float:
    """λmax of a symmetric 3 × 3 matrix, closed form (Smith 1961), no LAPACK call."""
    p1 = s[0, 1] ** 2 + s[0, 2] ** 2 + s[1, 2] ** 2
    q = (s[0, 0] + s[1, 1] + s[2, 2]) / 3.0
    if p1 <= 1e-30 * max(q * q, 1e-300):
        return float(max(s[0, 0], s[1, 1], s[2, 2]))
    p2 = (s[0, 0] - q) ** 2 + (s[1, 1] - q) ** 2 + (s[2, 2] - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    b00, b11, b22 = (s[0, 0] - q) / p, (s[1, 1] - q) / p, (s[2, 2] - q) / p
    b01, b02, b12 = s[0, 1] / p, s[0, 2] / p, s[1, 2] / p
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    r = min(1.0, max(-1.0, 0.5 * det))
    return float(q + 2.0 * p * math.cos(math.acos(r) / 3.0))


@nb.njit(cache=True)
def heading_cost(stat: FloatArray, psi: float) -> float:
    """min over both axes of the summed thesis residual at heading offset ψ: Σₙ tr Sₙ − λmax(Sₙ)."""
    s = np.empty((3, 3))
    total = 0.0
    c, sn = math.cos(psi), math.sin(psi)
    for n in range(2):
        _s_at(stat, n, c, sn, s)
        total += s[0, 0] + s[1, 1] + s[2, 2] - largest_eigenvalue(s)
    return total


@nb.njit(cache=True)
def fit_heading(stat: FloatArray, prior: float) -> float:
    """The heading offset ψ̂ (rad, within ±π) of sensor 2's magnetic heading against sensor 1's that
    best explains all data so far, with a prior pull ``prior``·2(1 − cos ψ) towards 0 (the
    magnetometers agree). Where the gyros cannot see the heading (motion in one plane) the prior
    decides. Coarse search over the circle every 5°, then every 0.5° around the best.
    """
    best_psi = 0.0
    best = heading_cost(stat, 0.0)
    for k in range(1, 72):
        psi = -math.pi + k * (2.0 * math.pi / 72.0)
        cost = heading_cost(stat, psi) + prior * 2.0 * (1.0 - math.cos(psi))
        if cost < best:
            best, best_psi = cost, psi
    centre = best_psi
    for k in range(-10, 11):
        psi = centre + k * math.radians(0.5)
        cost = heading_cost(stat, psi) + prior * 2.0 * (1.0 - math.cos(psi))
        if cost < best:
            best, best_psi = cost, psi
    return (best_psi + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=True)
def heading_observability(stat: FloatArray, psi: float, prior: float) -> float:
    """How much the data alone pin the heading offset down at ψ: the rise of ``heading_cost`` 10°
    either side of ψ over the rise of the prior (``prior``·2(1 − cos ψ)) over the same step. Above 1
    the gyros see the heading better than the prior states it; in motion in one plane (squats, seated
    extensions) it is near 0 and a wrong magnetic heading cannot be told from a right one."""
    step = math.radians(10.0)
    here = heading_cost(stat, psi)
    rise = 0.5 * (heading_cost(stat, psi + step) + heading_cost(stat, psi - step)) - here
    return rise / max(prior * 2.0 * (1.0 - math.cos(step)), 1e-300)


@nb.njit(cache=True)
def axis_cost(stat: FloatArray, n: int, x: float, y: float, z: float) -> float:
    """Σₜ cₜ ‖dₙ,ₜ × j‖² = jᵀ (tr(Sₙ) I − Sₙ) j at the heading offset last given to ``refresh`` (the
    filter uses 0: the magnetometers' own heading) for the unit axis j = (x, y, z) of sensor n ∈ {0, 1}."""
    s = stat[n, M_ROWS:, :3]
    tr = s[0, 0] + s[1, 1] + s[2, 2]
    q = (
        x * (s[0, 0] * x + s[0, 1] * y + s[0, 2] * z)
        + y * (s[1, 0] * x + s[1, 1] * y + s[1, 2] * z)
        + z * (s[2, 0] * x + s[2, 1] * y + s[2, 2] * z)
    )
    return float(tr - q)


@nb.njit(cache=True)
def metropolis_correct(
    stat: FloatArray, p1: FloatArray, p2: FloatArray, o1: FloatArray, o2: FloatArray,
    rng: np.random.Generator, use_stat: bool, rel: FloatArray, rel_scale: float,
) -> int:  # fmt: skip
    """Accept each moved particle (p1ᵢ, p2ᵢ) from its parent (o1ᵢ, o2ᵢ) with probability
    min(1, exp(cost(parent) − cost(moved))); a rejected one goes back to its parent.

    cost = the thesis term at the magnetometers' heading (``axis_cost``, if ``use_stat``) plus
    ``rel_scale`` times the relative-orientation misfit (``pipeline.axis.relative.relative_cost``,
    if rel_scale > 0). The roughening kernel (Gaussian jitter, renormalised) is symmetric to first
    order, so this is the Metropolis rule for the target exp(−cost). All arrays (N, 3), unit rows.
    Returns the number accepted.
    """
    accepted = 0
    for i in range(p1.shape[0]):
        old = 0.0
        new = 0.0
        if use_stat:
            old += axis_cost(stat, 0, o1[i, 0], o1[i, 1], o1[i, 2])
            old += axis_cost(stat, 1, o2[i, 0], o2[i, 1], o2[i, 2])
            new += axis_cost(stat, 0, p1[i, 0], p1[i, 1], p1[i, 2])
            new += axis_cost(stat, 1, p2[i, 0], p2[i, 1], p2[i, 2])
        if rel_scale > 0.0:
            old += rel_scale * relative_cost(rel, o1[i], o2[i])
            new += rel_scale * relative_cost(rel, p1[i], p2[i])
        if new <= old or rng.random() < math.exp(old - new):
            accepted += 1
        else:
            for k in range(3):
                p1[i, k] = o1[i, k]
                p2[i, k] = o2[i, k]
    return accepted
