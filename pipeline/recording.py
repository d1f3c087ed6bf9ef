"""Two-IMU recordings: the in-memory arrays and the one-sample view the online pipeline consumes.

Frames and units (the recording CSV contract, see README):
- sensor 1 is proximal (thigh), sensor 2 distal (shank); every vector is in its own sensor's frame;
- ``t`` in s, strictly increasing, any rate (irregular allowed);
- ``gyr`` in rad/s, ``acc`` in m/s² (specific force, about +9.81 m/s² *up* at rest);
- ``mag`` in any consistent unit (µT preferred); a row without a new magnetometer sample holds NaN.
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: The recording CSV header, exactly, in order. The six ``mag`` columns may be absent.
CSV_COLUMNS: tuple[str, ...] = (
    "t",
    "gyr1_x", "gyr1_y", "gyr1_z", "acc1_x", "acc1_y", "acc1_z", "mag1_x", "mag1_y", "mag1_z",
    "gyr2_x", "gyr2_y", "gyr2_z", "acc2_x", "acc2_y", "acc2_z", "mag2_x", "mag2_y", "mag2_z",
)  # fmt: skip
CSV_COLUMNS_6D: tuple[str, ...] = tuple(c for c in CSV_COLUMNS if not c.startswith("mag"))


@dataclass(frozen=True, slots=True)
class Sample:
    """One sample pair, as a live source delivers it.

    Attributes:
        t: time in s.
        gyr1, acc1: (3,) rad/s and m/s², sensor-1 (thigh) frame.
        mag1: (3,) sensor-1 frame, or None when this sample carries no new magnetometer reading.
        gyr2, acc2: (3,) rad/s and m/s², sensor-2 (shank) frame.
        mag2: (3,) sensor-2 frame, or None.
    """

    t: float
    gyr1: FloatArray
    acc1: FloatArray
    mag1: FloatArray | None
    gyr2: FloatArray
    acc2: FloatArray
    mag2: FloatArray | None


@dataclass(frozen=True, slots=True)
class Recording:
    """A whole two-IMU recording; time is axis 0.

    Attributes:
        t: (N,) s, strictly increasing.
        gyr1, acc1, gyr2, acc2: (N, 3) rad/s and m/s², each in its sensor's frame.
        mag1, mag2: (N, 3) or None when the recording has no magnetometer; NaN rows where no new
            magnetometer sample arrived (lower mag rate).
    """

    t: FloatArray
    gyr1: FloatArray
    acc1: FloatArray
    gyr2: FloatArray
    acc2: FloatArray
    mag1: FloatArray | None = None
    mag2: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def has_mag(self) -> bool:
        return self.mag1 is not None and self.mag2 is not None

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """Nominal sample rate from the median time step (Hz)."""
        if len(self) < 2:
            return 0.0
        return float(1.0 / np.median(np.diff(self.t)))

    def sample(self, k: int) -> Sample:
        """Sample ``k`` as the online pipeline sees it (NaN magnetometer rows become None)."""
        m1 = None if self.mag1 is None or not np.all(np.isfinite(self.mag1[k])) else self.mag1[k]
        m2 = None if self.mag2 is None or not np.all(np.isfinite(self.mag2[k])) else self.mag2[k]
        return Sample(
            t=float(self.t[k]),
            gyr1=self.gyr1[k],
            acc1=self.acc1[k],
            mag1=m1,
            gyr2=self.gyr2[k],
            acc2=self.acc2[k],
            mag2=m2,
        )

    def rows(self, keep: NDArray[np.bool_]) -> Recording:
        """The rows where ``keep`` (N,) is True, as a new recording (e.g. lost packets)."""
        return self._take(keep)

    def slice(self, start: int, stop: int) -> Recording:
        """Rows ``start:stop`` as a new recording."""
        return self._take(slice(start, stop))

    def _take(self, index: NDArray[np.bool_] | builtins.slice) -> Recording:
        """Every column indexed alike (a boolean mask copies, a slice views)."""
        return Recording(
            t=self.t[index],
            gyr1=self.gyr1[index],
            acc1=self.acc1[index],
            gyr2=self.gyr2[index],
            acc2=self.acc2[index],
            mag1=None if self.mag1 is None else self.mag1[index],
            mag2=None if self.mag2 is None else self.mag2[index],
        )


# --------------------------------------------------------------------------------------------------
# CSV reading, writing and validation
# --------------------------------------------------------------------------------------------------

GyrUnit = Literal["rad/s", "deg/s"]

#: Limits of the unit plausibility checks (see :func:`validate`).
GYR_MAX_RAD_S = 35.0  # ≈ 2000 deg/s, the largest common gyroscope range
GYR_MOVING_RAD_S = 0.3  # rows above this |gyr| count as "moving" for the median check
GYR_MOVING_MEDIAN_MAX_RAD_S = 10.0  # a median of 570 deg/s during motion is not a human leg
ACC_NORM_RANGE_M_S2 = (4.9, 19.6)  # median ‖acc‖ between 0.5 g and 2 g
DT_MAX_S = 2.0  # a median time step above this is not seconds (toy files step 1 s)

_AXES = ("x", "y", "z")


class RecordingError(ValueError):
    """A recording (CSV file or in-memory arrays) that breaks the recording contract.

    Attributes:
        row: 1-based row number as in the CSV file (header = row 1, first data row = row 2), or None.
            For an in-memory recording, sample ``k`` is row ``k + 2`` (its row when written).
        column: the CSV column name concerned, or None.
        value: the offending cell text (or value), or None.
        reason: the message without the location prefix.
    """

    def __init__(
        self, reason: str, *, row: int | None = None, column: str | None = None, value: str | None = None
    ) -> None:
        self.reason = reason
        self.row = row
        self.column = column
        self.value = value
        super().__init__(_format_error(reason, row, column, value))

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild_error, (self.reason, self.row, self.column, self.value))


def _rebuild_error(reason: str, row: int | None, column: str | None, value: str | None) -> RecordingError:
    return RecordingError(reason, row=row, column=column, value=value)


def _format_error(reason: str, row: int | None, column: str | None, value: str | None) -> str:
    parts = []
    if row is not None:
        parts.append(f"row {row}")
    if column is not None:
        parts.append(f"column {column}")
    if value is not None:
        parts.append(f"value {value!r}")
    text = f"{', '.join(parts)}: {reason}" if parts else reason
    return " ".join(text.splitlines())


# The CSV reader/writer and the validation live in pipeline.recording_csv; re-exported here, where
# callers expect them (`from pipeline.recording import read_csv`).
from pipeline.recording_csv import (  # noqa: E402
    iter_csv_chunks,
    iter_csv_rows,
    read_csv,
    read_csv_with_extra,
    validate,
    write_csv,
)

__all__ = [
    "ACC_NORM_RANGE_M_S2",
    "CSV_COLUMNS",
    "CSV_COLUMNS_6D",
    "GYR_MAX_RAD_S",
    "GYR_MOVING_MEDIAN_MAX_RAD_S",
    "GYR_MOVING_RAD_S",
    "GyrUnit",
    "Recording",
    "RecordingError",
    "Sample",
    "iter_csv_chunks",
    "iter_csv_rows",
    "read_csv",
    "read_csv_with_extra",
    "validate",
    "write_csv",
]
