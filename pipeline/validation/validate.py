"""One recording against its optical reference: every metric, a short summary, optional PNG plots."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from pipeline.recording import GyrUnit, Recording
from pipeline.validation import _quat
from pipeline.validation.ground_truth import GroundTruth, ground_truth
from pipeline.validation.metrics import (
    AngleComparison,
    AxisVariability,
    ComparisonError,
    axis_error_deg,
    axis_variability,
    compare_angles,
    settling_time,
)
from pipeline.validation.reference import Reference, load_reference

if TYPE_CHECKING:
    from pipeline import PipelineParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ResultLike(Protocol):
    """The fields of ``pipeline.Result`` that validation reads (any object with them will do)."""

    @property
    def t(self) -> FloatArray: ...  # (N,) s
    @property
    def angle_deg(self) -> FloatArray: ...  # (N,) deg, NaN before the first estimate
    @property
    def j1(self) -> FloatArray: ...  # (N, 3) sensor-1 frame
    @property
    def j2(self) -> FloatArray: ...  # (N, 3) sensor-2 frame
    @property
    def converged(self) -> BoolArray: ...  # (N,)
    @property
    def q1(self) -> FloatArray: ...  # (N, 4) wxyz q_earth_sensor1
    @property
    def q2(self) -> FloatArray: ...  # (N, 4) wxyz q_earth_sensor2


@dataclass(frozen=True)
class ValidationReport:
    """Accuracy of one pipeline run against the optical reference.

    Attributes:
        name: label (file stem).
        truth: reference axis, angle and glitch rows.
        whole: angle comparison over the whole trial.
        settled: angle comparison for t ≥ t0 + t_settle_s (offset refitted on that window).
        converged_only: whole-trial comparison with the estimate set to NaN where the pipeline does not
            report convergence (its NaN count is how much output that hides).
        t_settle_s: start of the settled window, s after the first reference row.
        t: (N,) s, estimate times.
        axis_err1_deg, axis_err2_deg: (N,) deg, sign-free error of j1 / j2 against the reference axis.
        axis_settle_5_s, axis_settle_2_s: s from the start until the worse of the two axis errors stays
            below 5° / 2° to the end; NaN if it never does.
        axis_err_settled_deg: median of the worse axis error over the settled window, deg.
        variability: spread of j1 over converged rows in the settled window (thesis Table 4.1).
        rel_orientation_err_deg: median angle of (q1⁻¹q2 estimated)⁻¹ ⊗ (q1⁻¹q2 optical) over the
            settled window, deg (needs no common earth frame; shows relative-heading drift).
        converged_fraction: share of estimate rows flagged converged.
        plots: PNG files written.
    """

    name: str
    truth: GroundTruth
    whole: AngleComparison
    settled: AngleComparison
    converged_only: AngleComparison
    t_settle_s: float
    t: FloatArray
    axis_err1_deg: FloatArray
    axis_err2_deg: FloatArray
    axis_settle_5_s: float
    axis_settle_2_s: float
    axis_err_settled_deg: float
    variability: AxisVariability
    rel_orientation_err_deg: float
    converged_fraction: float
    plots: tuple[Path, ...] = field(default=())

    def summary_lines(self) -> list[str]:
        """A one-screen summary (≤ 12 lines)."""

        def s(x: float) -> str:
            return "never" if not math.isfinite(x) else f"{x:.1f} s"

        j1, j2 = self.truth.j1, self.truth.j2
        glitches = self.truth.glitch_rows
        lines = [
            f"validation: {self.name}",
            f"  reference axis j1 = ({j1[0]:+.4f}, {j1[1]:+.4f}, {j1[2]:+.4f}), "
            f"j2 = ({j2[0]:+.4f}, {j2[1]:+.4f}, {j2[2]:+.4f})",
            f"  reference glitch rows dropped: {glitches if glitches else 'none'}",
            f"  angle, whole trial: {self.whole.describe()}",
            f"  angle, t ≥ {self.t_settle_s:g} s:  {self.settled.describe()}",
            f"  angle, converged: {self.converged_only.describe()}",
            f"  axis error < 5° from {s(self.axis_settle_5_s)}, < 2° from {s(self.axis_settle_2_s)}; "
            f"median after {self.t_settle_s:g} s {self.axis_err_settled_deg:.2f}°",
            f"  axis variability (std of j1 coords, converged, t ≥ {self.t_settle_s:g} s): "
            f"{self.variability.std_mean:.4f} (angular rms {self.variability.angular_rms_deg:.2f}°)",
            f"  relative orientation error (median, t ≥ {self.t_settle_s:g} s): "
            f"{self.rel_orientation_err_deg:.2f}°",
            f"  converged on {100.0 * self.converged_fraction:.1f}% of samples",
        ]
        if self.plots:
            lines.append(f"  plots in {self.plots[0].parent}: " + ", ".join(p.name for p in self.plots))
        return lines


def _aligned_estimate(
    result: ResultLike, t_ref: FloatArray, angle_ref: FloatArray, cmp: AngleComparison
) -> FloatArray:
    """The estimate on the reference rows with the comparison's sign, lag and offset applied.

    Put on the reference's 360° branch, as the comparison wraps differences.
    """
    t = result.t
    idx = np.clip(np.searchsorted(t, t_ref), 1, t.size - 1)
    nearest = np.where(t_ref - t[idx - 1] <= t[idx] - t_ref, idx - 1, idx) + cmp.lag_samples
    ok = (nearest >= 0) & (nearest < t.size)
    out = np.full(t_ref.shape, np.nan)
    if math.isfinite(cmp.offset_deg):
        out[ok] = cmp.sign * result.angle_deg[nearest[ok]] + cmp.offset_deg
        on_ref = np.isfinite(angle_ref) & np.isfinite(out)
        out[on_ref] = angle_ref[on_ref] + (out[on_ref] - angle_ref[on_ref] + 180.0) % 360.0 - 180.0
    return out


def validate(
    recording: Recording,
    reference: Reference,
    result: ResultLike,
    *,
    report_dir: str | Path | None = None,
    name: str = "recording",
    t_settle_s: float = 10.0,
    max_lag_samples: int = 3,
    imu_lag_s: float = 0.0,
) -> ValidationReport:
    """Compare a pipeline result with the optical reference of the same recording.

    Args:
        recording: the IMU recording the result came from (its gyroscopes find reference glitches).
        reference: optical orientations of both IMUs, on the recording's clock.
        result: ``pipeline.process(recording, ...)`` output (or anything with its fields).
        report_dir: if given, write ``<name>_angle.png`` and ``<name>_axis.png`` there.
        name: label for the summary and file names.
        t_settle_s: the settled window starts this long after the first reference row, s.
        max_lag_samples: lag search range of the angle comparison, estimate rows.
        imu_lag_s: IMU clock lag behind the reference for glitch detection, s.
    """
    n = len(recording)
    if result.t.shape != (n,) or result.j1.shape != (n, 3) or result.j2.shape != (n, 3):
        raise ComparisonError(
            f"result does not match the recording: {n} rows, result t {result.t.shape}, "
            f"j1 {result.j1.shape}, j2 {result.j2.shape}"
        )
    truth = ground_truth(
        reference, t_imu=recording.t, gyr1=recording.gyr1, gyr2=recording.gyr2, imu_lag_s=imu_lag_s
    )
    t0 = float(reference.t[0])
    t_min = t0 + t_settle_s
    whole = compare_angles(
        result.t, result.angle_deg, reference.t, truth.angle_deg, max_lag_samples=max_lag_samples
    )
    settled = compare_angles(
        result.t, result.angle_deg, reference.t, truth.angle_deg, max_lag_samples=max_lag_samples, t_min=t_min
    )
    converged_only = compare_angles(
        result.t,
        np.where(result.converged, result.angle_deg, np.nan),
        reference.t,
        truth.angle_deg,
        max_lag_samples=max_lag_samples,
    )
    err1 = axis_error_deg(result.j1, truth.j1)
    err2 = axis_error_deg(result.j2, truth.j2)
    worst = np.fmax(err1, err2)
    worst[~(np.isfinite(err1) & np.isfinite(err2))] = np.nan
    after = result.t >= t_min
    variability = axis_variability(result.j1, result.converged & after)

    # relative orientation, estimate row matched to reference row by time (lag of the comparison)
    idx = np.clip(np.searchsorted(reference.t, result.t), 1, len(reference) - 1)
    near = np.where(result.t - reference.t[idx - 1] <= reference.t[idx] - result.t, idx - 1, idx)
    q_rel_est = _quat.mul(_quat.conj(result.q1), result.q2)
    q_rel_ref = _quat.mul(_quat.conj(reference.q1[near]), reference.q2[near])
    d = _quat.mul(_quat.conj(q_rel_est), q_rel_ref)
    rel_err = np.degrees(2.0 * np.arccos(np.clip(np.abs(d[:, 0]), 0.0, 1.0)))
    rel_sel = after & ~truth.glitch[near] & np.isfinite(rel_err)
    rel_med = float(np.median(rel_err[rel_sel])) if rel_sel.any() else math.nan

    plots: tuple[Path, ...] = ()
    if report_dir is not None:
        from pipeline import report

        out = Path(report_dir)
        aligned = _aligned_estimate(result, reference.t, truth.angle_deg, whole)
        plots = (
            report.plot_angle(
                out / f"{name}_angle.png",
                reference.t,
                truth.angle_deg,
                aligned,
                title=f"{name}: knee angle, RMSE {whole.rmse_deg:.2f}° whole, {settled.rmse_deg:.2f}° after",
                t_settle_s=t_min,
            ),
            report.plot_axes(
                out / f"{name}_axis.png",
                result.t,
                result.j1,
                result.j2,
                truth.j1,
                truth.j2,
                err1_deg=err1,
                err2_deg=err2,
                converged=result.converged,
                title=f"{name}: knee axis",
            ),
        )
    return ValidationReport(
        name=name,
        truth=truth,
        whole=whole,
        settled=settled,
        converged_only=converged_only,
        t_settle_s=t_settle_s,
        t=result.t,
        axis_err1_deg=err1,
        axis_err2_deg=err2,
        axis_settle_5_s=settling_time(result.t, worst, 5.0),
        axis_settle_2_s=settling_time(result.t, worst, 2.0),
        axis_err_settled_deg=float(np.nanmedian(worst[after]))
        if np.isfinite(worst[after]).any()
        else math.nan,
        variability=variability,
        rel_orientation_err_deg=rel_med,
        converged_fraction=float(np.mean(result.converged)) if n else math.nan,
        plots=plots,
    )


def run_validate(
    rec_path: str | Path,
    ref_path: str | Path,
    report_dir: str | Path | None,
    params: PipelineParams | None = None,
    seed: int = 0,
    *,
    gyr_unit: GyrUnit = "rad/s",
    allow_extra: bool = False,
) -> ValidationReport:
    """Read a recording and its reference, run the pipeline, validate, and (optionally) plot.

    This is what ``python -m pipeline validate REC.csv --reference REF.csv --report DIR`` calls; print
    ``report.summary_lines()``. ``gyr_unit`` and ``allow_extra`` as in ``pipeline.recording.read_csv``.
    """
    from pipeline import PipelineParams, process
    from pipeline.recording import read_csv

    recording = read_csv(rec_path, gyr_unit=gyr_unit, allow_extra=allow_extra)
    reference = load_reference(ref_path)
    result = process(recording, params if params is not None else PipelineParams(), seed=seed)
    name = Path(rec_path).name.removesuffix(".gz").removesuffix(".csv")
    return validate(recording, reference, result, report_dir=report_dir, name=name)
