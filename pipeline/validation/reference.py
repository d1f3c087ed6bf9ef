"""Optical reference orientations: the ``t,q1_w..q2_z`` CSV and its in-memory form.

File contract (one header line, then one row per optical frame):
``t,q1_w,q1_x,q1_y,q1_z,q2_w,q2_x,q2_y,q2_z`` where ``t`` is in s (strictly increasing) and ``q1``,
``q2`` are wxyz unit quaternions rotating sensor-1 / sensor-2 frame vectors into the optical
reference frame (``q_ref_sensor``). Column order may differ; extra columns are ignored.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

REFERENCE_COLUMNS: tuple[str, ...] = (
    "t", "q1_w", "q1_x", "q1_y", "q1_z", "q2_w", "q2_x", "q2_y", "q2_z",
)  # fmt: skip

#: A quaternion whose norm is further than this from 1 is rejected, not silently normalised.
UNIT_NORM_TOLERANCE = 1e-2


class ReferenceError(ValueError):
    """A reference file or array that does not meet the contract; the message names row and column."""


@dataclass(frozen=True, slots=True)
class Reference:
    """Optical orientation of both IMUs; time is axis 0.

    Attributes:
        t: (N,) s, strictly increasing.
        q1: (N, 4) wxyz unit quaternions, sensor-1 frame → optical reference frame.
        q2: (N, 4) wxyz unit quaternions, sensor-2 frame → optical reference frame.
    """

    t: FloatArray
    q1: FloatArray
    q2: FloatArray

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.t.ndim != 1 or n < 2:
            raise ReferenceError(f"t must have shape (N,) with N >= 2, got {self.t.shape}")
        for name, q in (("q1", self.q1), ("q2", self.q2)):
            if q.shape != (n, 4):
                raise ReferenceError(f"{name} must have shape ({n}, 4), got {q.shape}")
        steps = np.diff(self.t)
        bad = np.flatnonzero(~(steps > 0.0))
        if bad.size:
            k = int(bad[0]) + 1
            raise ReferenceError(
                f"t must be strictly increasing: row {k} has t={self.t[k]!r} after t={self.t[k - 1]!r}"
            )

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def rate_hz(self) -> float:
        """Nominal rate from the median time step (Hz)."""
        return float(1.0 / np.median(np.diff(self.t)))

    def take(self, rows: NDArray[np.bool_] | NDArray[np.intp]) -> Reference:
        """The reference restricted to ``rows`` (boolean mask or indices)."""
        return Reference(t=self.t[rows], q1=self.q1[rows], q2=self.q2[rows])


def load_reference(path: str | Path) -> Reference:
    """Read a reference CSV (see module docstring).

    Rows are numbered as data rows from 0 (the header is not counted), matching the row index of the
    resulting arrays. Raises ReferenceError naming the row and column of the first bad value.
    """
    path = Path(path)
    try:
        handle = path.open(newline="")
    except OSError as err:
        raise ReferenceError(f"cannot open reference file {path}: {err}") from err
    with handle:
        reader = csv.reader(handle)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            expected = ",".join(REFERENCE_COLUMNS)
            raise ReferenceError(f"{path}: empty file, expected header {expected}") from None
        missing = [c for c in REFERENCE_COLUMNS if c not in header]
        if missing:
            raise ReferenceError(f"{path}: missing column(s) {', '.join(missing)} in header {header}")
        index = [header.index(c) for c in REFERENCE_COLUMNS]
        values: list[list[float]] = []
        for row_no, row in enumerate(reader):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                raise ReferenceError(f"{path}: row {row_no} has {len(row)} fields, header has {len(header)}")
            parsed: list[float] = []
            for col, i in zip(REFERENCE_COLUMNS, index, strict=True):
                cell = row[i].strip()
                try:
                    x = float(cell)
                except ValueError:
                    msg = f"{path}: row {row_no}, column {col}: not a number: {cell!r}"
                    raise ReferenceError(msg) from None
                if not math.isfinite(x):
                    raise ReferenceError(f"{path}: row {row_no}, column {col}: not finite: {cell!r}")
                parsed.append(x)
            values.append(parsed)
    if len(values) < 2:
        raise ReferenceError(f"{path}: need at least 2 data rows, got {len(values)}")
    data = np.asarray(values, dtype=np.float64)
    for name, cols in (("q1", slice(1, 5)), ("q2", slice(5, 9))):
        norm = np.linalg.norm(data[:, cols], axis=1)
        bad = np.flatnonzero(np.abs(norm - 1.0) > UNIT_NORM_TOLERANCE)
        if bad.size:
            k = int(bad[0])
            raise ReferenceError(
                f"{path}: row {k}, columns {name}_w..{name}_z: quaternion norm {norm[k]:.4f} is not 1"
            )
        data[:, cols] /= norm[:, None]
    try:
        return Reference(t=data[:, 0].copy(), q1=data[:, 1:5].copy(), q2=data[:, 5:9].copy())
    except ReferenceError as err:
        raise ReferenceError(f"{path}: {err}") from err
