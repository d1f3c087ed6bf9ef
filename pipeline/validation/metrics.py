"""Accuracy metrics: angle RMSE with sign/offset/lag search, axis error, axis variability, settling time."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ComparisonError(ValueError):
    """Inputs that cannot be compared; the message names the argument and the bad value."""


def _wrap_deg(x: FloatArray) -> FloatArray:
    out: FloatArray = (x + 180.0) % 360.0 - 180.0
    return out


@dataclass(frozen=True, slots=True)
class AngleComparison:
    """Estimate against reference after the best sign, lag and constant offset.

    The model is ``ref[k] ≈ sign · est[i(k) + lag] + offset`` where ``i(k)`` is the estimate row
    nearest in time to reference row ``k``; ``lag > 0`` means the estimate lags the reference.
    Differences are wrapped to [-180, 180) and the offset is their circular mean, so a 360° jump in
    either series is not counted as error.

    Attributes:
        rmse_deg: RMSE after removing the best constant offset, deg (NaN if nothing to compare).
        rmse_no_offset_deg: RMSE with the same sign and lag but no offset removed, deg; meaningful only
            when the estimate's zero is known (e.g. a zero-pose calibration).
        max_abs_deg: largest absolute error after offset removal, deg.
        sign: +1 or -1.
        lag_samples: estimate rows, in [-max_lag_samples, max_lag_samples].
        offset_deg: the removed offset, deg.
        n: number of compared pairs.
        n_nan: reference rows in the window whose (lagged) estimate is NaN; a failure mode, not hidden:
            these rows are excluded from the RMSE and counted here instead.
        n_window: reference rows in the window (t ≥ t_min) with a finite reference and an estimate row
            (NaN or not) at the chosen lag; ``n + n_nan == n_window``.
    """

    rmse_deg: float
    rmse_no_offset_deg: float
    max_abs_deg: float
    sign: int
    lag_samples: int
    offset_deg: float
    n: int
    n_nan: int
    n_window: int

    @property
    def nan_fraction(self) -> float:
        return self.n_nan / self.n_window if self.n_window else math.nan

    def describe(self) -> str:
        """One line: RMSE, RMSE without offset removal ("raw"), sign, lag, offset, counts."""
        return (
            f"RMSE {self.rmse_deg:.2f}° (raw {self.rmse_no_offset_deg:.2f}°, max {self.max_abs_deg:.1f}°), "
            f"sign {self.sign:+d}, lag {self.lag_samples:+d}, offset {self.offset_deg:+.2f}°, "
            f"n={self.n}, NaN {self.n_nan} ({100.0 * self.nan_fraction:.1f}%)"
        )


def _match_rows(t_est: FloatArray, t_ref: FloatArray) -> NDArray[np.intp]:
    """Index of the estimate row nearest each reference time, −1 if none within half a step."""
    idx = np.clip(np.searchsorted(t_est, t_ref), 1, t_est.size - 1)
    left = t_ref - t_est[idx - 1]
    right = t_est[idx] - t_ref
    nearest = np.where(left <= right, idx - 1, idx)
    half = 0.5 * float(np.median(np.diff(t_est))) * (1.0 + 1e-6)
    ok = np.abs(t_est[nearest] - t_ref) <= half
    return np.where(ok, nearest, -1).astype(np.intp)


def compare_angles(
    t_est: FloatArray,
    angle_est: FloatArray,
    t_ref: FloatArray,
    angle_ref: FloatArray,
    *,
    max_lag_samples: int = 3,
    t_min: float | None = None,
) -> AngleComparison:
    """RMSE of an angle estimate against a reference, searching sign (±1) and lag (±max_lag_samples).

    Only reference rows with ``t_ref ≥ t_min`` (if given) and a finite reference angle count; the
    offset is fitted on those rows. The lag and sign are chosen on the rows whose estimate is finite at
    every lag searched, so all candidates are scored on the same rows; the reported numbers then use all
    rows finite at the chosen lag.

    Args:
        t_est: (N,) s, strictly increasing, roughly uniform.
        angle_est: (N,) deg, may hold NaN (no estimate yet).
        t_ref: (M,) s.
        angle_ref: (M,) deg, may hold NaN (dropped reference rows).
        max_lag_samples: lag search range in estimate rows.
        t_min: start of the scored window, s (same clock as ``t_ref``).
    """
    if t_est.ndim != 1 or angle_est.shape != t_est.shape or t_est.size < 2:
        raise ComparisonError(
            f"t_est and angle_est must be (N,) with N >= 2, got {t_est.shape}, {angle_est.shape}"
        )
    if t_ref.ndim != 1 or angle_ref.shape != t_ref.shape:
        raise ComparisonError(f"t_ref and angle_ref must be (M,), got {t_ref.shape}, {angle_ref.shape}")
    if max_lag_samples < 0:
        raise ComparisonError(f"max_lag_samples must be >= 0, got {max_lag_samples}")
    if not np.all(np.diff(t_est) > 0.0):
        raise ComparisonError("t_est must be strictly increasing")
    window = np.isfinite(angle_ref)
    if t_min is not None:
        window &= t_ref >= t_min
    rows = np.flatnonzero(window)
    base = _match_rows(t_est, t_ref[rows])
    lags = np.arange(-max_lag_samples, max_lag_samples + 1)
    cand = base[None, :] + lags[:, None]
    inside = (base[None, :] >= 0) & (cand >= 0) & (cand < t_est.size)
    est = np.where(inside, angle_est[np.clip(cand, 0, t_est.size - 1)], np.nan)
    ref = angle_ref[rows]
    common = np.all(np.isfinite(est), axis=0)
    if not common.any():
        n_window = int(np.count_nonzero(inside[max_lag_samples]))
        return AngleComparison(math.nan, math.nan, math.nan, 1, 0, math.nan, 0, n_window, n_window)
    best: tuple[float, int, int] | None = None
    for li, cand_lag in enumerate(lags.tolist()):
        for sign in (1, -1):
            d = _wrap_deg(ref[common] - sign * est[li, common])
            off = math.degrees(math.atan2(np.mean(np.sin(np.radians(d))), np.mean(np.cos(np.radians(d)))))
            rmse = float(np.sqrt(np.mean(_wrap_deg(d - off) ** 2)))
            # prefer the smaller |lag| and the + sign on exact ties, so results do not depend on loop order
            key = (rmse, abs(cand_lag), -sign)
            if best is None or key < (best[0], abs(best[1]), -best[2]):
                best = (rmse, cand_lag, sign)
    assert best is not None
    _, lag, sign = best
    li = lag + max_lag_samples
    e = est[li, inside[li]]
    r = ref[inside[li]]
    ok = np.isfinite(e)
    d = _wrap_deg(r[ok] - sign * e[ok])
    off = math.degrees(math.atan2(np.mean(np.sin(np.radians(d))), np.mean(np.cos(np.radians(d)))))
    res = _wrap_deg(d - off)
    return AngleComparison(
        rmse_deg=float(np.sqrt(np.mean(res**2))),
        rmse_no_offset_deg=float(np.sqrt(np.mean(d**2))),
        max_abs_deg=float(np.max(np.abs(res))),
        sign=sign,
        lag_samples=lag,
        offset_deg=off,
        n=int(np.count_nonzero(ok)),
        n_nan=int(np.count_nonzero(~ok)),
        n_window=int(e.size),
    )


def axis_error_deg(j_est: FloatArray, j_true: FloatArray) -> FloatArray:
    """Sign-free angle between axes: ``arccos(|ĵ_est · ĵ_true|)``, deg in [0, 90].

    Args:
        j_est: (N, 3) axis estimates (any length; NaN rows give NaN).
        j_true: (3,) or (N, 3) true axis, same frame as ``j_est``.

    Returns:
        (N,) deg.
    """
    j_est = np.asarray(j_est, dtype=np.float64)
    j_true = np.asarray(j_true, dtype=np.float64)
    if j_est.ndim != 2 or j_est.shape[1] != 3:
        raise ComparisonError(f"j_est must have shape (N, 3), got {j_est.shape}")
    if j_true.shape not in ((3,), j_est.shape):
        raise ComparisonError(f"j_true must have shape (3,) or {j_est.shape}, got {j_true.shape}")
    n_est = np.linalg.norm(j_est, axis=1)
    n_true = np.linalg.norm(j_true, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(np.sum(j_est * j_true, axis=-1)) / (n_est * n_true)
    out: FloatArray = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    out[~np.isfinite(cos)] = np.nan
    return out


@dataclass(frozen=True, slots=True)
class AxisVariability:
    """Spread of an axis estimate over a window (thesis Table 4.1 reports per-coordinate std).

    Attributes:
        std_xyz: (3,) standard deviation of the unit-axis coordinates (sign-aligned), unitless.
        std_mean: mean of ``std_xyz`` (one number per trial, as in Table 4.1).
        angular_rms_deg: RMS angle between each estimate and their mean direction, deg.
        n: rows used.
    """

    std_xyz: FloatArray
    std_mean: float
    angular_rms_deg: float
    n: int


def axis_variability(j: FloatArray, mask: BoolArray | None = None) -> AxisVariability:
    """Axis variability of ``j (N, 3)`` over rows where ``mask`` (N,) is True and ``j`` is finite.

    Rows are normalised and sign-aligned with their dominant direction before the statistics, so a
    sign flip of the estimate does not count as variability.
    """
    if j.ndim != 2 or j.shape[1] != 3:
        raise ComparisonError(f"j must have shape (N, 3), got {j.shape}")
    use = np.all(np.isfinite(j), axis=1)
    if mask is not None:
        if mask.shape != (j.shape[0],):
            raise ComparisonError(f"mask must have shape ({j.shape[0]},), got {mask.shape}")
        use &= mask
    v = j[use]
    v = v[np.linalg.norm(v, axis=1) > 0.0]
    if v.shape[0] == 0:
        nan3 = np.full(3, np.nan)
        return AxisVariability(nan3, math.nan, math.nan, 0)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    direction = np.linalg.svd(v, full_matrices=False)[2][0]
    v = np.where((v @ direction < 0.0)[:, None], -v, v)
    mean = np.mean(v, axis=0)
    err = axis_error_deg(v, mean / np.linalg.norm(mean))
    std = np.std(v, axis=0)
    return AxisVariability(std, float(np.mean(std)), float(np.sqrt(np.mean(err**2))), int(v.shape[0]))


def settling_time(t: FloatArray, err: FloatArray, threshold: float, *, t_start: float | None = None) -> float:
    """Time after ``t_start`` from which ``err`` stays below ``threshold`` until the end.

    NaN errors count as not below. Returns ``t_settle − t_start`` in s (``t_start`` defaults to
    ``t[0]``), 0.0 if the error is below from the start, NaN if it never settles (or is above at the
    last sample).

    Args:
        t: (N,) s; err: (N,) any unit, same as ``threshold``.
    """
    if t.shape != err.shape or t.ndim != 1:
        raise ComparisonError(f"t and err must be (N,), got {t.shape}, {err.shape}")
    t0 = float(t[0]) if t_start is None else t_start
    sel = t >= t0
    tt, ee = t[sel], err[sel]
    if tt.size == 0:
        return math.nan
    above = ~(ee < threshold)
    if not above.any():
        return float(tt[0] - t0)
    last = int(np.flatnonzero(above)[-1])
    if last == tt.size - 1:
        return math.nan
    return float(tt[last + 1] - t0)
