"""The hinge in the relative orientation: R1 j1 = Rz(ψ) R2 j2 at every sample, one heading offset ψ.

For a hinge the knee axis seen from the thigh (R1 j1, earth frame of sensor 1) and from the shank
(R2 j2, earth frame of sensor 2) is one line. The two orientation filters share "up" but not
necessarily "north" (no magnetometer: each filter's heading is arbitrary; a disturbed one: off by
tens of degrees), so the frames differ by a turn ψ about the vertical, constant while the headings
drift slowly. Equivalently Qψ(t) = R1ᵀ Rz(ψ) R2 maps j2 to j1 at every sample: the axis is the
vector that all relative orientations leave fixed (the rotation-vector reference axis of thesis
§3.2.1 is this idea on optical orientations).

The fit of a pair (j1, j2) to all data so far is j1ᵀ Q̄ψ j2 with Q̄ψ = Σₜ cₜ Qψ(t). Since
Rz(ψ) = cos ψ·P + sin ψ·J + E (P = diag(1, 1, 0), J the quarter turn about z, E = e_z e_zᵀ),

    Q̄ψ = cos ψ·A + sin ψ·B + C,   A = Σ cₜ R1ᵀ P R2,  B = Σ cₜ R1ᵀ J R2,  C = Σ cₜ R1ᵀ E R2,

three 3 × 3 sufficient statistics. For each pair the best ψ is closed-form (``profile_headings``):
with a = j1ᵀAj2, b = j1ᵀBj2, c = j1ᵀCj2 the fit is max over ψ and the sign of j1 of
|a cos ψ + b sin ψ + c| = √(a² + b²) + |c|. One ψ for the whole memory, not one per sample: a
heading free at every sample (the hinge heading correction applied per sample) lets soft tissue
bend the axis of planar motion 10-40° (a nuisance parameter per sample, Neyman & Scott 1948).

Where ψ cannot be seen (the thigh still in one inclination, a seated extension), every ψ fits and
the still segment's axis is free about the vertical: the term then says nothing about that
direction, which is the truth of such data.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.axis.sphere import rotate_column

FloatArray = NDArray[np.float64]

#: slices of the statistics array (4, 3, 3): A, B, C, the total weight at [R_W, 0, 0] (s), and a
#: prior on the heading offset: its centre ψ̂ (rad) at [R_W, 0, 1] and strength λ (s) at [R_W, 0, 2]
R_A = 0
R_B = 1
R_C = 2
R_W = 3


def new_relative() -> FloatArray:
    """Zeroed statistics (4, 3, 3): A, B, C (dimensionless sums times s) and the weight (s)."""
    return np.zeros((4, 3, 3))


@nb.njit(cache=True)
def accumulate_relative(
    rel: FloatArray, r1: FloatArray, r2: FloatArray, weight: float, forget: float
) -> None:
    """Add one sample of weight ``weight`` (s) after decaying the statistics by (1 − forget).

    r1, r2: (3, 3) q_earth_sensor of each sensor as matrices (each filter's own north).
    """
    keep = 1.0 - forget
    for i in range(3):
        for j in range(3):
            a = r1[0, i] * r2[0, j] + r1[1, i] * r2[1, j]
            b = r1[1, i] * r2[0, j] - r1[0, i] * r2[1, j]
            c = r1[2, i] * r2[2, j]
            rel[R_A, i, j] = keep * rel[R_A, i, j] + weight * a
            rel[R_B, i, j] = keep * rel[R_B, i, j] + weight * b
            rel[R_C, i, j] = keep * rel[R_C, i, j] + weight * c
    rel[R_W, 0, 0] = keep * rel[R_W, 0, 0] + weight


@nb.njit(cache=True)
def _bilinear(m: FloatArray, u: FloatArray, i: int, v: FloatArray) -> float:
    """u[i]ᵀ m v[i] for rows i of (N, 3) arrays u, v."""
    s = 0.0
    for r in range(3):
        s += u[i, r] * (m[r, 0] * v[i, 0] + m[r, 1] * v[i, 1] + m[r, 2] * v[i, 2])
    return s


@nb.njit(cache=True)
def _best_heading(rel: FloatArray, a: float, b: float, c: float) -> tuple[float, float, float]:
    """max over ψ and the sign s of j1 of s(a cos ψ + b sin ψ + c) + λ cos(ψ − ψ̂) (the prior of
    [R_W, 0, 1:3]; λ = 0: none). Returns (the maximum, cos ψ, sin ψ) at the best ψ."""
    lam = rel[R_W, 0, 2]
    pc, ps = lam * math.cos(rel[R_W, 0, 1]), lam * math.sin(rel[R_W, 0, 1])
    best, bc, bs = -1e300, 1.0, 0.0
    for sg in (1.0, -1.0):
        x, y = sg * a + pc, sg * b + ps
        rho = math.sqrt(x * x + y * y)
        if rho + sg * c > best:
            best = rho + sg * c
            if rho > 1e-12:
                bc, bs = x / rho, y / rho
            else:
                bc, bs = 1.0, 0.0
    return best, bc, bs


@nb.njit(cache=True)
def profile_headings(rel: FloatArray, p1: FloatArray, p2: FloatArray, hd: FloatArray) -> None:
    """Each particle's best heading offset over all data so far: hd[:, i] = (cos ψᵢ, sin ψᵢ), hd (2, N).

    ψᵢ maximises the summed |(R1 j1) · Rz(ψ) R2 j2| (√(a² + b²) + |c| at its best), plus the prior's
    pull towards ψ̂ when λ > 0 (``relative_cost`` is the same quantity as a misfit). With no data
    yet ψᵢ = 0.
    """
    wt = rel[R_W, 0, 0]
    for i in range(p1.shape[0]):
        if wt <= 0.0:
            hd[0, i], hd[1, i] = 1.0, 0.0
            continue
        a = _bilinear(rel[R_A], p1, i, p2)
        b = _bilinear(rel[R_B], p1, i, p2)
        c = _bilinear(rel[R_C], p1, i, p2)
        _, hd[0, i], hd[1, i] = _best_heading(rel, a, b, c)


@nb.njit(cache=True)
def orientation_loglik(
    c1: FloatArray, c2: FloatArray, r1: FloatArray, r2: FloatArray, hd: FloatArray, scale: float,
    out: FloatArray,
) -> None:  # fmt: skip
    """out[i] += −scale·(1 − |(R1 j1ᵢ) · Rz(ψᵢ) R2 j2ᵢ|): the hinge in this sample's orientations.

    c1, c2: (3, N) the particles as columns (``sphere.to_columns``); r1, r2 (3, 3) as in
    ``accumulate_relative``; hd (2, N) the heading offsets of ``profile_headings``.
    1 − |cos θ| ≈ θ²/2 for an angle θ between the two views of the axis, so scale = 1/σ² (rad⁻²)
    gives a Gaussian in θ of std σ.
    """
    cos_psi, sin_psi = hd[0], hd[1]
    for i in range(c1.shape[1]):
        ax, ay, az = rotate_column(r1, c1, i)
        bx, by, bz = rotate_column(r2, c2, i)
        c, s = cos_psi[i], sin_psi[i]
        dot = ax * (c * bx - s * by) + ay * (s * bx + c * by) + az * bz
        out[i] -= scale * (1.0 - abs(dot))


@nb.njit(cache=True)
def relative_cost(rel: FloatArray, j1: FloatArray, j2: FloatArray) -> float:
    """Misfit of the unit pair (j1, j2) (3,) to all data so far: W − (√(a² + b²) + |c|), in s.

    W(1 − fit) with the best heading offset: the summed 1 − |cos θₜ| of the two views of the axis,
    which is what ``orientation_loglik`` adds up sample by sample (times its scale / dt_ref). With a
    prior (λ > 0) it adds λ(1 − cos(ψ − ψ̂)) at the best ψ.
    """
    a = b = c = 0.0
    for r in range(3):
        u = j1[r]
        a += u * (rel[R_A, r, 0] * j2[0] + rel[R_A, r, 1] * j2[1] + rel[R_A, r, 2] * j2[2])
        b += u * (rel[R_B, r, 0] * j2[0] + rel[R_B, r, 1] * j2[1] + rel[R_B, r, 2] * j2[2])
        c += u * (rel[R_C, r, 0] * j2[0] + rel[R_C, r, 1] * j2[1] + rel[R_C, r, 2] * j2[2])
    best, _, _ = _best_heading(rel, a, b, c)
    return float(rel[R_W, 0, 0] + rel[R_W, 0, 2] - best)


@nb.njit(cache=True)
def _sorted_singular(rel: FloatArray, psi: float, q: FloatArray) -> tuple[float, float]:
    """q := Q̄ψ / W (3, 3); returns its misfit 1 − σ₁ and variety 1 − σ₂ (σ₁ ≥ σ₂ ≥ σ₃ its
    singular values)."""
    wt = rel[R_W, 0, 0]
    c, s = math.cos(psi), math.sin(psi)
    for i in range(3):
        for j in range(3):
            q[i, j] = (c * rel[R_A, i, j] + s * rel[R_B, i, j] + rel[R_C, i, j]) / wt
    ev = np.linalg.eigvalsh(q.T @ q)  # ascending
    return 1.0 - math.sqrt(max(ev[2], 0.0)), 1.0 - math.sqrt(max(ev[1], 0.0))


@nb.njit(cache=True)
def _misfit(rel: FloatArray, psi: float, q: FloatArray) -> float:
    return _sorted_singular(rel, psi, q)[0]


@nb.njit(cache=True)
def _golden_misfit(rel: FloatArray, lo: float, hi: float, q: FloatArray) -> float:
    """The ψ in [lo, hi] of least misfit (golden-section search, 12 steps)."""
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = _misfit(rel, a, q), _misfit(rel, b, q)
    for _ in range(12):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = _misfit(rel, a, q)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = _misfit(rel, b, q)
    return 0.5 * (lo + hi)


#: misfit floor, 1 − cos 0.8°: below it two headings fit equally well (noise-free data, or a still
#: thigh, where every heading fits), and their ratio must not tell them apart
MISFIT_FLOOR = 1e-4
#: a second minimum at least this far from the best (rad) that fits within TIE of it and explains
#: TIE_VARIETY times the rotation is the hinge, and the best one the rigid-body mode (see fit_relative)
TIE_GAP = math.radians(45.0)
TIE = 1.2
TIE_VARIETY = 2.0
#: a rigid-body mode barely turns: below this variety (≈ 18° of standard deviation). Planar motion
#: always has two exact fits, knee = θ₂ − θ₁ and the turn about the same axis −(θ₁ + θ₂) of the
#: segments' pitches θₙ; only where the second one is nearly still (a squat) does variety tell which
#: is the knee (sitting down, then seated extensions: 0.13 for the knee, 0.45 for the other)
RIGID_VARIETY = 0.05


@nb.njit(cache=True)
def fit_relative(rel: FloatArray, j1: FloatArray, j2: FloatArray, info: FloatArray, steps: int = 72) -> float:
    """The pair that all relative orientations so far leave most nearly fixed; returns its variety.

    Over the heading offset ψ (a grid of ``steps``, then a golden-section search) it minimises the
    misfit 1 − σ₁ of Q̄ψ / W (σ₁ ≥ σ₂ its singular values; 1 − σ₂, the variety, is about half the
    variance of the flexion angle in rad²). One trap: with ψ off by about π, thigh and shank turning
    against each other in a squat look like one rigid body; Q̄ψ is then near one rotation and fits
    every pair about as well as the hinge fits its soft tissue. So where a second minimum, distinct
    from the best, fits nearly as well (TIE) and explains far more rotation (TIE_VARIETY), it is
    taken. Writes j2 = the right singular vector of σ₁ and j1 = Q̄ψ j2 / ‖·‖ (3,), unit; returns
    1 − σ₂ (0 with no data).

    ``info`` (3,) gets the heading offset ψ̂ (rad, in [0, 2π)) and how decisively it beats ψ̂ + π
    where ψ̂ + π is that rigid-body mode (it explains less than 1 / TIE_VARIETY of the rotation, and
    less than RIGID_VARIETY): the ratio of their misfits per variety (MISFIT_FLOOR added to each
    misfit); else 1, since
    there the two branches differ by small misfits that orientation error can make (an ideal
    seated extension: 3·10⁻⁴, and the "worse" branch was the right one), and the angle stage's own
    branch evidence is better. ψ̂ is the hinge heading the angle stage needs (the turn that brings
    sensor 2's north onto sensor 1's). info[2] is the fit's misfit 1 − σ₁ (1 with no data): one ψ
    cannot fit data across a change of relative heading (a magnetometer turned by a local field, a
    slipped sensor), and then the misfit is large.
    """
    info[0] = 0.0
    info[1] = 1.0
    info[2] = 1.0
    if rel[R_W, 0, 0] <= 0.0:
        return 0.0
    q = np.empty((3, 3))
    mis = np.empty(steps)
    var = np.empty(steps)
    for k in range(steps):
        mis[k], var[k] = _sorted_singular(rel, 2.0 * math.pi * k / steps, q)
    a = int(np.argmin(mis))
    b = -1
    for k in range(steps):
        gap = abs((k - a + 0.5 * steps) % steps - 0.5 * steps) * 2.0 * math.pi / steps
        # a second minimum of its own: a grid point on the slope of the best one's valley is none.
        # (Early on every heading fits within MISFIT_FLOOR, and the point 45° up the slope, which
        # turns the knee more, won the tie: the real hinge's first 0.3 s of motion fitted 19-21°
        # off the axis, against 1-2° at the best heading)
        local = mis[k] <= mis[(k - 1) % steps] and mis[k] <= mis[(k + 1) % steps]
        if gap > TIE_GAP and local and (b < 0 or mis[k] < mis[b]):
            b = k
    best = a
    if b >= 0 and mis[b] + MISFIT_FLOOR <= TIE * (mis[a] + MISFIT_FLOOR) and var[b] > TIE_VARIETY * var[a]:
        best = b
    half = math.pi / steps
    x = 2.0 * math.pi * best / steps
    psi = _golden_misfit(rel, x - 2.0 * half, x + 2.0 * half, q)
    m_flip, v_flip = _sorted_singular(rel, psi + math.pi, q)
    m_here, v_here = _sorted_singular(rel, psi, q)
    info[0] = psi % (2.0 * math.pi)
    info[2] = m_here
    if v_flip < min(v_here / TIE_VARIETY, RIGID_VARIETY):
        by_misfit = (m_flip + MISFIT_FLOOR) / (m_here + MISFIT_FLOOR)
        info[1] = by_misfit * v_here / max(v_flip, 1e-12)
    _, vec = np.linalg.eigh(q.T @ q)  # q holds Q̄ψ̂ / W
    for i in range(3):
        j2[i] = vec[i, 2]
    n = 0.0
    for i in range(3):
        j1[i] = q[i, 0] * j2[0] + q[i, 1] * j2[1] + q[i, 2] * j2[2]
        n += j1[i] * j1[i]
    n = math.sqrt(n)
    if n < 1e-12:
        return 0.0
    for i in range(3):
        j1[i] /= n
    return v_here
