"""Resampling schemes with one contract: ``scheme(w, u, ancestors)`` fills ``ancestors`` (M,) int64.

``w`` (N,) normalised weights, ``u`` a uniform draw in [0, 1) (the only randomness, drawn by the caller
from its injected generator). Every scheme is unbiased: E[copies of i] = M·wᵢ (tested).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

RESIDUAL_SYSTEMATIC = 0
SYSTEMATIC = 1
RESAMPLING_SCHEMES: dict[str, int] = {"residual_systematic": RESIDUAL_SYSTEMATIC, "systematic": SYSTEMATIC}


@nb.njit(cache=True)
def effective_sample_size(w: FloatArray) -> float:
    """N_eff = 1 / Σ wᵢ² for normalised weights ``w`` (thesis eq. 3.8)."""
    s = 0.0
    for i in range(w.shape[0]):
        s += w[i] * w[i]
    return 1.0 / s if s > 0.0 else 0.0


@nb.njit(cache=True)
def residual_systematic(w: FloatArray, u: float, ancestors: IntArray) -> None:
    """Residual systematic resampling (RSR, Bolić, Djurić & Hong 2004; thesis 3.4.3).

    One pass over the particles, no sorting, no cumulative sum: particle m gets
    nₘ = ⌊(wₘ − U)·M⌋ + 1 copies and U ← U + nₘ/M − wₘ, with U₀ = u/M.
    """
    m_out = ancestors.shape[0]
    big_u = u / m_out
    k = 0
    n = w.shape[0]
    for m in range(n):
        copies = int(math.floor((w[m] - big_u) * m_out)) + 1  # noqa: RUF046 (numba typing)
        if copies > 0:
            for _ in range(copies):
                if k < m_out:
                    ancestors[k] = m
                    k += 1
            big_u += copies / m_out - w[m]
        else:
            big_u -= w[m]
    # floating-point round-off can leave the last slot empty: fill with the heaviest particle
    if k < m_out:
        best = 0
        for m in range(n):
            if w[m] > w[best]:
                best = m
        while k < m_out:
            ancestors[k] = best
            k += 1


@nb.njit(cache=True)
def systematic(w: FloatArray, u: float, ancestors: IntArray) -> None:
    """Systematic resampling: one uniform offset, M evenly spaced points through the cumulative weights."""
    m_out = ancestors.shape[0]
    n = w.shape[0]
    c = w[0]
    j = 0
    for k in range(m_out):
        point = (u + k) / m_out
        while point > c and j < n - 1:
            j += 1
            c += w[j]
        ancestors[k] = j


@nb.njit(cache=True)
def resample(scheme: int, w: FloatArray, u: float, ancestors: IntArray) -> None:
    """Dispatch to the scheme with id ``scheme`` (see RESAMPLING_SCHEMES)."""
    if scheme == SYSTEMATIC:
        systematic(w, u, ancestors)
    else:
        residual_systematic(w, u, ancestors)


def ancestors_for(scheme: str, w: FloatArray, rng: np.random.Generator, m: int | None = None) -> IntArray:
    """Python entry point: ancestors (M,) for normalised weights ``w`` (N,) using ``scheme`` by name."""
    if scheme not in RESAMPLING_SCHEMES:
        raise ValueError(f"unknown resampling scheme {scheme!r}; choose one of {sorted(RESAMPLING_SCHEMES)}")
    w = np.ascontiguousarray(w, dtype=np.float64)
    if w.ndim != 1 or w.size == 0 or not np.isclose(w.sum(), 1.0) or np.any(w < 0):
        raise ValueError("weights must be a non-empty 1-D array of non-negative values summing to 1")
    out = np.empty(w.size if m is None else m, dtype=np.int64)
    resample(RESAMPLING_SCHEMES[scheme], w, float(rng.random()), out)
    return out
