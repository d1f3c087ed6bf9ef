"""Single-IMU orientation filters (``q_earth_sensor``, wxyz, earth ENU z up) behind one protocol.

``make_orientation_filter("aqua" | "vqf", rate_hz=...)`` builds one; ``DEFAULT_FILTER`` is the better of
the two on the BROAD benchmark (``benchmarks/results/broad.md``).
"""

from __future__ import annotations

from pipeline.orientation.aqua import AquaFilter, AquaParams, AquaParamsError
from pipeline.orientation.base import OrientationFilter, OrientationInputError
from pipeline.orientation.factory import (
    DEFAULT_FILTER,
    FILTER_NAMES,
    UnknownFilterError,
    make_orientation_filter,
)
from pipeline.orientation.vqf_filter import VqfFilter, VqfParams, VqfParamsError

__all__ = [
    "DEFAULT_FILTER",
    "FILTER_NAMES",
    "AquaFilter",
    "AquaParams",
    "AquaParamsError",
    "OrientationFilter",
    "OrientationInputError",
    "UnknownFilterError",
    "VqfFilter",
    "VqfParams",
    "VqfParamsError",
    "make_orientation_filter",
]
