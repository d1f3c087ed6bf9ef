"""Validation against optical capture: reference axis and angle, glitch removal, accuracy metrics.

Public API::

    ref = load_reference("trial.gt_quat.csv")
    j1, j2 = reference_axis(ref.q1, ref.q2, ref.rate_hz)
    angle = reference_angle(ref.q1, ref.q2, j1)
    report = validate(recording, ref, result, report_dir="out/")   # or run_validate(paths...)
    print("\\n".join(report.summary_lines()))
"""

from pipeline.validation.ground_truth import (
    GroundTruth,
    ReferenceAxisParams,
    detect_reference_glitches,
    fill_rows,
    ground_truth,
    reference_angle,
    reference_axis,
    relative_quat,
    relative_rate,
)
from pipeline.validation.metrics import (
    AngleComparison,
    AxisVariability,
    ComparisonError,
    axis_error_deg,
    axis_variability,
    compare_angles,
    settling_time,
)
from pipeline.validation.reference import REFERENCE_COLUMNS, Reference, ReferenceError, load_reference
from pipeline.validation.tables import TableError, rmse_table
from pipeline.validation.validate import ResultLike, ValidationReport, run_validate, validate

__all__ = [
    "REFERENCE_COLUMNS",
    "AngleComparison",
    "AxisVariability",
    "ComparisonError",
    "GroundTruth",
    "Reference",
    "ReferenceAxisParams",
    "ReferenceError",
    "ResultLike",
    "TableError",
    "ValidationReport",
    "axis_error_deg",
    "axis_variability",
    "compare_angles",
    "detect_reference_glitches",
    "fill_rows",
    "ground_truth",
    "load_reference",
    "reference_angle",
    "reference_axis",
    "relative_quat",
    "relative_rate",
    "rmse_table",
    "run_validate",
    "settling_time",
    "validate",
]
