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
proposal's yardstick, not the filter's weights: the weights keep the heading-free hybrid model,
so a wrong magnetic heading (a disturbed field) can bend the moves but never decides alone.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def new_statistics() -> FloatArray:
    """Zeroed statistics (2, 3, 3): S1 in sensor-1, S2 in sensor-2 coordinates, s²/rad² · rad²/s²."""
    return np.zeros((2, 3, 3))


@nb.njit(cache=True)
def accumulate(
    stat: FloatArray, r1: FloatArray, r2: FloatArray, g1: FloatArray, g2: FloatArray, c: float, forget: float
) -> None:
    """stat := (1 − forget)·stat + c·[d1 d1ᵀ, d2 d2ᵀ] for one sample.

    r1, r2 (3, 3): q_earth_sensor of each sensor (same heading reference); g1, g2 (3,) rad/s in
    their sensor frames; c ≥ 0 the sample's likelihood scale; forget in [0, 1].
    """
    # earth-frame rates u = R g, then d1 = g1 − R1ᵀ u2, d2 = g2 − R2ᵀ u1 (no allocation: per sample)
    u1x = r1[0, 0] * g1[0] + r1[0, 1] * g1[1] + r1[0, 2] * g1[2]
    u1y = r1[1, 0] * g1[0] + r1[1, 1] * g1[1] + r1[1, 2] * g1[2]
    u1z = r1[2, 0] * g1[0] + r1[2, 1] * g1[1] + r1[2, 2] * g1[2]
    u2x = r2[0, 0] * g2[0] + r2[0, 1] * g2[1] + r2[0, 2] * g2[2]
    u2y = r2[1, 0] * g2[0] + r2[1, 1] * g2[1] + r2[1, 2] * g2[2]
    u2z = r2[2, 0] * g2[0] + r2[2, 1] * g2[1] + r2[2, 2] * g2[2]
    d10 = g1[0] - (r1[0, 0] * u2x + r1[1, 0] * u2y + r1[2, 0] * u2z)
    d11 = g1[1] - (r1[0, 1] * u2x + r1[1, 1] * u2y + r1[2, 1] * u2z)
    d12 = g1[2] - (r1[0, 2] * u2x + r1[1, 2] * u2y + r1[2, 2] * u2z)
    d20 = g2[0] - (r2[0, 0] * u1x + r2[1, 0] * u1y + r2[2, 0] * u1z)
    d21 = g2[1] - (r2[0, 1] * u1x + r2[1, 1] * u1y + r2[2, 1] * u1z)
    d22 = g2[2] - (r2[0, 2] * u1x + r2[1, 2] * u1y + r2[2, 2] * u1z)
    d1 = (d10, d11, d12)
    d2 = (d20, d21, d22)
    keep = 1.0 - forget
    for a in range(3):
        for b in range(3):
            stat[0, a, b] = keep * stat[0, a, b] + c * d1[a] * d1[b]
            stat[1, a, b] = keep * stat[1, a, b] + c * d2[a] * d2[b]


@nb.njit(cache=True)
def axis_cost(stat: FloatArray, n: int, x: float, y: float, z: float) -> float:
    """Σₜ cₜ ‖dₙ,ₜ × j‖² = jᵀ (tr(Sₙ) I − Sₙ) j for the unit axis j = (x, y, z) of sensor n ∈ {0, 1}."""
    s = stat[n]
    tr = s[0, 0] + s[1, 1] + s[2, 2]
    q = (
        x * (s[0, 0] * x + s[0, 1] * y + s[0, 2] * z)
        + y * (s[1, 0] * x + s[1, 1] * y + s[1, 2] * z)
        + z * (s[2, 0] * x + s[2, 1] * y + s[2, 2] * z)
    )
    return float(tr - q)


@nb.njit(cache=True)
def metropolis_correct(
    stat: FloatArray, p1: FloatArray, p2: FloatArray, o1: FloatArray, o2: FloatArray, rng: np.random.Generator
) -> int:
    """Accept each moved particle (p1ᵢ, p2ᵢ) from its parent (o1ᵢ, o2ᵢ) with probability
    min(1, exp(cost(parent) − cost(moved))); a rejected one goes back to its parent.

    The roughening kernel is symmetric, so this is the Metropolis rule for the target
    exp(−cost). All arrays (N, 3), unit rows. Returns the number accepted.
    """
    accepted = 0
    for i in range(p1.shape[0]):
        old = axis_cost(stat, 0, o1[i, 0], o1[i, 1], o1[i, 2]) + axis_cost(
            stat, 1, o2[i, 0], o2[i, 1], o2[i, 2]
        )
        new = axis_cost(stat, 0, p1[i, 0], p1[i, 1], p1[i, 2]) + axis_cost(
            stat, 1, p2[i, 0], p2[i, 1], p2[i, 2]
        )
        if new <= old or rng.random() < math.exp(old - new):
            accepted += 1
        else:
            for k in range(3):
                p1[i, k] = o1[i, k]
                p2[i, k] = o2[i, k]
    return accepted
