"""Two-IMU recordings: the in-memory arrays and the one-sample view the online pipeline consumes.

Frames and units (the recording CSV contract, see README):
- sensor 1 is proximal (thigh), sensor 2 distal (shank); every vector is in its own sensor's frame;
- ``t`` in s, strictly increasing, any rate (irregular allowed);
- ``gyr`` in rad/s, ``acc`` in m/s² (specific force, about +9.81 m/s² *up* at rest);
- ``mag`` in any consistent unit (µT preferred); a row without a new magnetometer sample holds NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    def slice(self, start: int, stop: int) -> Recording:
        """Rows ``start:stop`` as a new recording."""
        return Recording(
            t=self.t[start:stop],
            gyr1=self.gyr1[start:stop],
            acc1=self.acc1[start:stop],
            gyr2=self.gyr2[start:stop],
            acc2=self.acc2[start:stop],
            mag1=None if self.mag1 is None else self.mag1[start:stop],
            mag2=None if self.mag2 is None else self.mag2[start:stop],
        )
